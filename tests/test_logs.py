"""The hardware log format (cosim/logs/format.py): what it reads, each of its refusals one by
one, and a run's log (``run --log``) read back against the run's own results.csv."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.exceptions import ConfigError
from cosim.logs.format import read_log, write_log
from cosim.logs.provenance import run_record
from cosim.logs.sink import log_path
from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR

HEADER = "t [s],Vp [V],Vy [V],theta [rad],psi [rad]"
ROWS = ["0.0,1.0,2.0,0.0,0.0", "0.002,1.5,2.5,0.001,0.002", "0.004,2.0,3.0,0.002,0.004"]


def write(tmp_path: Path, *lines: str, name: str = "log.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def refusal(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        read_log(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))
    return message


def test_the_minimal_log_with_comments_and_metadata(tmp_path):
    log = read_log(write(tmp_path, "# written in QUARC", "# sample_time: 0.002 s", "#",
                         HEADER, *ROWS))
    assert log.comments == ("written in QUARC", "sample_time: 0.002 s", "")
    assert log.metadata == {"sample_time": "0.002 s"}
    assert list(log.columns) == ["t", "Vp", "Vy", "theta", "psi"]
    assert np.array_equal(log["Vy"], [2.0, 2.5, 3.0]) and log.step == pytest.approx(0.002)
    assert not log.has("theta_dot") and log.duration == pytest.approx(0.004)


def test_column_order_is_free_extra_columns_ignored_and_optional_ones_read(tmp_path):
    log = read_log(write(tmp_path, "psi [rad],counter,theta_dot [rad/s],t [s],note [1],"
                         "theta [rad],Vy [V],Vp [V]",
                         "0.5,a,0.1,0.0,x,0.2,3.0,4.0", "0.6,b,0.2,0.01,y,0.3,3.5,4.5"))
    assert np.array_equal(log.t, [0.0, 0.01]) and np.array_equal(log["psi"], [0.5, 0.6])
    assert np.array_equal(log["theta_dot"], [0.1, 0.2]) and np.array_equal(log["Vp"], [4.0, 4.5])
    assert set(log.columns) == {"t", "Vp", "Vy", "theta", "psi", "theta_dot"}


def test_spaces_in_units_and_a_byte_order_mark_are_accepted(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_text("\ufeff" + "t [ s ],Vp [V],Vy [V],theta [rad],psi [rad],psi_dot [rad / s]\n"
                    "0,1,2,3,4,5\n0.1,1,2,3,4,5\n", encoding="utf-8")
    assert read_log(path).has("psi_dot")


def test_a_missing_required_column_is_named(tmp_path):
    message = refusal(write(tmp_path, "t [s],Vp [V],Vy [V],theta [rad]", "0,1,2,3", "1,1,2,3"))
    assert "missing required column 'psi [rad]'" in message


def test_a_column_without_its_unit_is_named(tmp_path):
    message = refusal(write(tmp_path, "t [s],Vp [V],Vy [V],theta,psi [rad]", *ROWS))
    assert "column 4 'theta' has no unit: name it 'theta [rad]'" in message


def test_a_column_in_another_unit_is_named(tmp_path):
    message = refusal(write(tmp_path, "t [s],Vp [V],Vy [V],theta [deg],psi [rad]", *ROWS))
    assert "column 'theta [deg]' is in [deg]: theta must be in rad" in message


def test_a_column_named_twice(tmp_path):
    message = refusal(write(tmp_path, HEADER + ",theta [rad]", "0,1,2,3,4,5", "1,1,2,3,4,5"))
    assert "column 'theta' appears twice (columns 4 and 6)" in message


def test_non_monotonic_time_names_the_row_and_line(tmp_path):
    message = refusal(write(tmp_path, "# a comment", HEADER, *ROWS, "0.003,1,2,3,4"))
    assert "row 4 (line 6): t = 0.003 s is not after the previous row's 0.004 s" in message


def test_a_repeated_time_is_refused_too(tmp_path):
    assert "row 2 (line 3)" in refusal(write(tmp_path, HEADER, ROWS[0], ROWS[0]))


def test_a_non_numeric_cell_names_row_and_column(tmp_path):
    message = refusal(write(tmp_path, HEADER, ROWS[0], "0.002,1.5,oops,0.001,0.002"))
    assert "row 2 (line 3), column 'Vy [V]': 'oops' is not a number" in message


def test_a_non_finite_cell_is_refused(tmp_path):
    message = refusal(write(tmp_path, HEADER, ROWS[0], "0.002,1.5,2,nan,0.002"))
    assert "column 'theta [rad]': 'nan' is not a finite number" in message


def test_a_short_row_a_late_comment_no_header_and_one_row(tmp_path):
    assert "row 2 (line 3) has 4 cells, the header 5" in refusal(
        write(tmp_path, HEADER, ROWS[0], "0.002,1,2,3"))
    assert "line 3: a comment after the header" in refusal(
        write(tmp_path, HEADER, ROWS[0], "# late", ROWS[1]))
    assert "no header row" in refusal(write(tmp_path, "# only comments"))
    assert "1 row of samples: a log needs at least 2" in refusal(write(tmp_path, HEADER, ROWS[0]))
    assert "log file not found" in refusal(tmp_path / "absent.csv")


def test_write_log_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(1)
    columns = {"t": np.arange(5) * 0.002, **{n: rng.normal(size=5) for n in
                                             ("Vp", "Vy", "theta", "psi", "psi_ref")}}
    log = read_log(write_log(tmp_path / "w.csv", columns, ["source: test"]))
    assert log.metadata == {"source": "test"}
    for name, values in columns.items():
        assert np.array_equal(log[name], values), name


def test_log_names_per_run():
    assert log_path(Path("a/run.csv"), "undisturbed", False) == Path("a/run.csv")
    assert log_path(Path("a/run.csv"), "undisturbed", True) == Path("a/run-undisturbed.csv")
    assert log_path(Path("run"), "disturbed", True) == Path("run-disturbed.csv")


def short_scenario(tmp_path: Path, seconds: float, name: str = "disturbed") -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("duration = 30.0", f"duration = {seconds}"))
    return path


def test_a_run_writes_a_log_that_reads_back_as_its_results(fmu_dir, tmp_path):
    """The disturbed lab case (noise, a started emulator's worth of columns): the log's
    voltages are the limited commands plus the noise, its angles the encoders, its rates
    the rate channels, its references the controller's; the comments rebuild the run."""
    log_file = tmp_path / "logs" / "run.csv"
    assert main(["run", "--scenario", str(short_scenario(tmp_path, 0.5)), "--fmu-dir", str(fmu_dir),
                 "--out", str(tmp_path / "out"), "--no-plots", "--no-progress",
                 "--log", str(log_file)]) == 0
    log = read_log(log_file)
    results, _ = read_result_csv(tmp_path / "out" / "disturbed" / "results.csv")
    assert log.metadata["status"] == "complete" and len(log.t) == 250
    assert np.array_equal(log.t, results["time"])
    assert np.array_equal(log["Vp"], np.clip(results["Vp"], -24, 24) + results["dVp"])
    assert np.any(results["dVp"] != 0)
    for name, source in (("theta", "theta_enc"), ("psi", "psi_enc"), ("theta_dot", "theta_rate"),
                         ("psi_dot", "psi_rate"), ("theta_ref", "theta_ref")):
        assert np.array_equal(log[name], results[source]), name
    record = run_record(log.metadata, log.path)
    assert record.scenario.name == "disturbed" and record.device is None
    assert record.plant.tau_rotor == 0.165 and record.spec.estimator == "Aero2Estimator"
    assert record.scenario.controller_values["gamma_psi"] > 0
    assert record.scenario.disturbance.enabled and record.scenario.disturbance.relative_to == "peak"
    assert "controller: IPBSMC" in log.comments
