"""``python -m cosim replay``: the twin against a log. A log the project simulated is replayed
by the same fmu_src code, so open and closed loop reproduce it to the integrator's accuracy
(to the bit here); a lab's log without comments replays open loop, and in closed loop with
--scenario; the restarts are exact from an exact state; refusals in one line."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.logs.format import read_log, write_log
from cosim.logs.twin import simulate
from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR
from fmu_src.parameters import load_parameter_set


def short_scenario(tmp_path: Path, name: str, seconds: float) -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    assert "duration = 30.0" in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("duration = 30.0", f"duration = {seconds}"))
    return path


def run_logged(fmu_dir: Path, tmp_path: Path, name: str, seconds: float) -> Path:
    log = tmp_path / f"{name}.csv"
    assert main(["run", "--scenario", str(short_scenario(tmp_path, name, seconds)),
                 "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "runs"), "--no-plots",
                 "--no-progress", "--log", str(log)]) == 0
    return log


def replay(fmu_dir: Path, log: Path, out: Path, *extra: str) -> dict:
    assert main(["replay", str(log), "--fmu-dir", str(fmu_dir), "--out", str(out), *extra]) == 0
    return json.loads((out / "replay.json").read_text())


@pytest.mark.parametrize("name", ["verify_undisturbed", "disturbed"])
def test_a_simulated_log_replays_to_the_integrators_accuracy(fmu_dir, tmp_path, name, capsys):
    """verify_undisturbed: the exact plant (no encoders), disturbed: the lab plant with
    encoders, rate channels and the calibrated noise. Open loop (the log's voltages from
    the run's initial state) and closed loop (the scenario the log carries) both give the
    log back: within 1e-9 rad, and here to the bit."""
    log = run_logged(fmu_dir, tmp_path, name, 2.0)
    summary = replay(fmu_dir, log, tmp_path / "replay")
    printed = capsys.readouterr().out
    assert "open loop, free" in printed and f"closed loop ({name}, IPBSMC)" in printed
    for run in ("open_loop", "closed_loop"):
        for axis in ("theta", "psi"):
            assert summary["runs"][run][axis]["max_rad"] < 1e-9, (run, axis)
            assert summary["runs"][run][axis]["max_rad"] == 0.0, (run, axis)
    assert summary["closed_loop"]["voltage_rms_difference_V"] == {"Vp": 0.0, "Vy": 0.0}
    twin = read_log(tmp_path / "replay" / "twin_open_loop.csv")
    recorded = read_log(log)
    assert np.array_equal(twin["theta"], recorded["theta"])
    # The rate channels divide by the time their window spans: the plant FMU stamps a sample
    # t_k + h, the log k h, which differ in the last bits.
    assert np.max(np.abs(twin["psi_dot"] - recorded["psi_dot"])) < 1e-9
    assert load_parameter_set(tmp_path / "replay" / "twin.toml") == load_parameter_set(
        "aero2" if name.startswith("verify") else "aero2_hifi")
    for plot in ("replay_open_loop.png", "replay_spectrum.png", "replay_closed_loop.png"):
        assert (tmp_path / "replay" / plot).stat().st_size > 0


def test_another_twin_differs_and_a_lab_log_needs_its_scenario(fmu_dir, tmp_path, capsys):
    """The undisturbed log against the ideal aero2 set (no rotor lag, no friction): open loop
    the yaw runs away from the unit; the restarts bound the error; the same log without its
    comments (a lab's) replays open loop, then closed loop with --scenario."""
    log = run_logged(fmu_dir, tmp_path, "undisturbed", 4.0)
    summary = replay(fmu_dir, log, tmp_path / "aero2", "--plant-set", "aero2", "--no-plots",
                     "--restart-every", "1")
    free, restarted = summary["runs"]["open_loop"], summary["runs"]["open_loop_restarted"]
    assert summary["twin"] == "aero2" and free["psi"]["max_rad"] > 0.05
    assert restarted["psi"]["max_rad"] < free["psi"]["max_rad"] / 3
    assert summary["runs"]["closed_loop"]["psi"]["rms_rad"] > 1e-3
    assert set(free["theta"]["band_rms_rad"]) == {"0-0.1 Hz", "0.1-1 Hz", "1-10 Hz", "10-inf Hz"}

    recorded = read_log(log)
    lab = write_log(tmp_path / "lab.csv", recorded.columns, ["recorded by QUARC"])
    capsys.readouterr()
    summary = replay(fmu_dir, lab, tmp_path / "lab", "--no-plots")
    assert summary["twin"] == "aero2_hifi" and summary["closed_loop"] is None
    assert "give --scenario" in capsys.readouterr().out
    # The twin starts from the log's first reading (the unit at rest, encoders at 0).
    assert summary["start"] == {"theta_0": 0.0, "psi_0": 0.0, "theta_dot_0": 0.0, "psi_dot_0": 0.0}
    assert summary["runs"]["open_loop"]["psi"]["max_rad"] == 0.0
    summary = replay(fmu_dir, lab, tmp_path / "lab_closed", "--no-plots", "--scenario",
                     str(short_scenario(tmp_path, "undisturbed", 4.0)))
    assert summary["runs"]["closed_loop"]["theta"]["max_rad"] == 0.0


def test_a_scenario_whose_reference_is_not_the_logs_is_refused(fmu_dir, tmp_path, capsys):
    log = run_logged(fmu_dir, tmp_path, "undisturbed", 1.0)
    lab = write_log(tmp_path / "lab.csv", read_log(log).columns)
    capsys.readouterr()
    assert main(["replay", str(lab), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "r"),
                 "--no-plots", "--scenario", "verify_undisturbed"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert "theta reference is not the log's" in err


@pytest.mark.parametrize("args, message", [
    (["--restart-every", "0"], "--restart-every 0.0: must be finite and > 0 s"),
    (["--plant-set", "nosuch"], "unknown parameter set 'nosuch'"),
])
def test_bad_options_in_one_line(tmp_path, capsys, args, message):
    log = write_log(tmp_path / "lab.csv", {"t": np.arange(3) * 0.002, "Vp": np.zeros(3),
                                           "Vy": np.zeros(3), "theta": np.zeros(3),
                                           "psi": np.zeros(3)})
    assert main(["replay", str(log), "--out", str(tmp_path / "r"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and message in err


def test_restarts_from_the_true_state_are_exact(fmu_dir, tmp_path, aero2_hifi):
    """A restart sets the mechanical state before the sample's reading, and the rotor lag,
    the rate channels and the delays go on: restarted from the plant's true state every
    0.5 s, the twin reads the angles the unit read to the bit (a command delay included),
    its rates to round-off."""
    text = short_scenario(tmp_path, "undisturbed", 2.0).read_text()
    path = tmp_path / "delayed.toml"
    path.write_text(text.replace("[plant]", "[plant]\ndelay_command = 0.003"))
    runs = tmp_path / "runs"
    assert main(["run", "--scenario", str(path), "--fmu-dir", str(fmu_dir), "--out", str(runs),
                 "--no-plots", "--no-progress"]) == 0
    c, _ = read_result_csv(runs / "undisturbed" / "results.csv")
    true = np.column_stack([c["theta_true"], c["psi_true"], c["theta_dot_true"], c["psi_dot_true"]])
    params = aero2_hifi.with_values(delay_command=0.003)
    restarts = {k: true[k].tolist() for k in range(250, len(c["time"]), 250)}
    readings = simulate(params, c["time"], c["Vp"], c["Vy"], true[0].tolist(), restarts)
    for i, name in enumerate(("theta_enc", "psi_enc")):
        assert np.array_equal(readings[:, i], c[name]), name
    for i, name in enumerate(("theta_rate", "psi_rate"), start=2):  # time stamps: last bits
        assert np.max(np.abs(readings[:, i] - c[name])) < 1e-9, name
