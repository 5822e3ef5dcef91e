"""Robustness margins: the margin read from a sweep (known answers), the pass criterion, the
study files' margin fields and factor axes, the refusals before any run, and a margin
study on a tiny grid end to end over the built FMUs (two controllers, one engine each)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.exceptions import ConfigError
from cosim.report.metrics import flatten, run_metrics
from cosim.scenarios.scenario import SCENARIO_DIR
from cosim.studies.file import load_study
from cosim.studies.margins import MarginCriteria, format_range, grid_margins, margin_along
from cosim.studies.results import read_table

# --- the margin of a sweep, by hand ---------------------------------------------------------


def test_margin_is_the_passing_run_around_the_nominal_value():
    values = [0.25, 0.5, 1.0, 2.0, 3.0, 4.0]
    m = margin_along("K", values, 1.0, [False, True, True, True, False, True])
    # 4.0 passes again, but beyond a failing 3.0: the margin stops at the first failure.
    assert (m.low, m.high, m.low_at_edge, m.high_at_edge) == (0.5, 2.0, False, False)
    assert format_range(m, relative=False) == "0.5 .. 2"


def test_margin_at_the_ends_of_the_sweep_is_a_lower_bound():
    m = margin_along("K", [2.0, 0.5, 1.0], 1.0, [True, True, True])  # any order
    assert (m.low, m.high, m.low_at_edge, m.high_at_edge) == (0.5, 2.0, True, True)
    assert format_range(m, relative=True) == "≤0.5x .. ≥2x"


def test_a_controller_that_fails_at_the_nominal_point_has_no_margin():
    m = margin_along("K", [0.5, 1.0, 2.0], 1.0, [True, False, True])
    assert m.low is None and m.high is None
    assert format_range(m, relative=True) == "fails at nominal"


def test_a_sweep_without_the_nominal_value_is_an_error():
    with pytest.raises(ValueError, match="nominal"):
        margin_along("K", [0.5, 2.0], 1.0, [True, True])


def test_grid_margins_read_the_lines_through_the_nominal_point():
    # Pass where a * b <= 2: on the line b = 1 the margin of a is 0.5 .. 2; on a = 1 the
    # margin of b is 0.5 .. 2; the off-line points (a = 2, b = 2 fails) do not enter.
    a_values, b_values = [0.5, 1.0, 2.0, 4.0], [0.5, 1.0, 2.0, 4.0]
    rows = [({"a": a, "b": b}, a * b <= 2.0) for a in a_values for b in b_values]
    ma, mb = grid_margins([("a", a_values), ("b", b_values)], {"a": 1.0, "b": 1.0}, rows)
    assert (ma.low, ma.high, ma.low_at_edge, ma.high_at_edge) == (0.5, 2.0, True, False)
    assert (mb.low, mb.high) == (0.5, 2.0)


@pytest.mark.parametrize("status, metrics, expected", [
    ("complete", {"theta.steady_state_band": 0.05, "psi.steady_state_band": 0.08}, "pass"),
    ("complete", {"psi.steady_state_band": 0.0801}, "over_bound"),
    ("complete", {"Vp.saturated_fraction_steady": 0.011}, "saturated"),
    # The whole run's share is not the rule's: a start-up at the limit does not count.
    ("complete", {"Vp.saturated_fraction": 0.5}, "pass"),
    ("complete", {"psi.oscillation_amplitude": 0.0101}, "oscillating"),
    # A limit cycle fails whatever its error bound says; riding the limit comes first.
    ("complete", {"theta.oscillation_amplitude": 0.05, "psi.steady_state_band": 0.2},
     "oscillating"),
    ("complete", {"theta.oscillation_amplitude": 0.05, "Vy.saturated_fraction_steady": 0.2},
     "saturated"),
    ("complete", {"theta.steady_state_band": math.nan}, "failed"),
    ("complete", {"psi.oscillation_amplitude": math.nan}, "failed"),
    ("failed", {}, "failed"),
])
def test_pass_criterion(status, metrics, expected):
    metrics = {"theta.steady_state_band": 0.01, "psi.steady_state_band": 0.01,
               "Vp.saturated_fraction_steady": 0.0, "Vy.saturated_fraction_steady": 0.01,
               "theta.oscillation_amplitude": 0.002, "psi.oscillation_amplitude": 0.01, **metrics}
    criteria = MarginCriteria(0.08, 0.01, max_oscillation=0.01)
    assert criteria.verdict(status, metrics) == expected
    assert criteria.passes(status, metrics) is (expected == "pass")


def synthetic_run(duration: float, vp) -> dict[str, float]:
    """The flat metrics of a synthetic run of ``duration`` s judged from 6 s: a quiet
    tracking error, Vp(t) and Vy = 3 V."""
    t = np.arange(int(round(duration / 0.002))) * 0.002
    zero = np.zeros(len(t))
    columns = {"time": t, "theta_ref": zero, "psi_ref": zero, "theta_true": 0.005 * np.sin(0.3 * t),
               "psi_true": zero, "theta": zero, "psi": zero, "Vp": vp(t), "Vy": zero + 3.0}
    return flatten(run_metrics(columns, 0.002, 24.0, 0.05, 6.0))


@pytest.mark.parametrize("duration", [12.0, 20.0, 60.0])
def test_the_saturation_rule_judges_the_steady_window_whatever_the_run_length(duration):
    """Vp at +24 V for the first second (500 steps: a start-up), then 5 V: 1/12 to 1/60 of
    the run at the limit, which the whole run's share (over 1 %) would fail at every one of
    these lengths; none of the steady window, so the run passes at every length. Vp that
    rides the limit 10 % of the time in the steady window fails at every length."""
    criteria = MarginCriteria(0.08, 0.01)
    start_up = synthetic_run(duration, lambda t: np.where(t < 1.0, 24.0, 5.0))
    assert start_up["Vp.saturated_fraction"] == pytest.approx(1.0 / duration, rel=1e-3)
    assert start_up["Vp.saturated_fraction_steady"] == 0.0
    assert criteria.verdict("complete", start_up) == "pass"
    riding = synthetic_run(duration, lambda t: np.where((t >= 6.0) & (t % 1.0 < 0.1), 24.0, 5.0))
    assert riding["Vp.saturated_fraction_steady"] == pytest.approx(0.1, abs=0.002)
    assert criteria.verdict("complete", riding) == "saturated"


# --- study files ----------------------------------------------------------------------------

SHORT_SCENARIO_EDITS = (('name = "disturbed"', 'name = "short"'),
                        ("steady_state_from = 10.0", "steady_state_from = 1.5"))
TINY = """
name = "tiny"
scenario = "short.toml"
duration = 2.5
controllers = ["IPBSMC", "PID"]
plot_metrics = []
[margins]
bound = 0.09
max_saturated_fraction = 0.05
[grid]
"Aero2Plant.D_t" = { factors = [0.01, 1.0, 1.1] }
"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }
"""


def write_study(folder: Path, text: str = TINY, name: str = "tiny.toml") -> Path:
    scenario = (SCENARIO_DIR / "disturbed.toml").read_text(encoding="utf-8")
    for old, new in SHORT_SCENARIO_EDITS:
        assert old in scenario
        scenario = scenario.replace(old, new)
    (folder / "short.toml").write_text(scenario, encoding="utf-8")
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def test_factor_axes_scale_their_nominal_and_what_they_scale(tmp_path):
    study = load_study(write_study(tmp_path))
    nominal = {"Aero2Plant.D_t": 0.2, "Aero2Plant.Jy": 0.02, "Aero2Plant.Jy_pitch": 0.01}
    runs = study.runs(nominal)
    assert study.parameter_names == ["Aero2Plant.D_t", "Aero2Plant.Jy", "Aero2Plant.Jy_pitch"]
    assert len(runs) == 6
    assert runs[-1] == pytest.approx({"Aero2Plant.D_t": 0.22, "Aero2Plant.Jy": 0.024,
                                      "Aero2Plant.Jy_pitch": 0.012})
    assert study.axis_values(nominal)[0][1] == pytest.approx((0.002, 0.2, 0.22))


@pytest.mark.parametrize("edit, named", [
    (("factors = [0.01, 1.0, 1.1]", "factors = [-1.0, 1.0]"), "grid.Aero2Plant.D_t.factors"),
    (('"PID"]', '"PDI"]'), "unknown controller 'PDI'"),
    (('"PID"]', '"PID"]\ncontroller = "PID"'), "not both"),
    (("plot_metrics = []", 'plot_metrics = []\ngains = "best"'), "field 'gains'"),
    (("bound = 0.09", "bound = -1"), "margins.bound"),
    (("bound = 0.09\nmax_saturated_fraction = 0.05\n", ""), "margins.bound"),  # [margins] empty
    (('scales = ["Aero2Plant.Jy_pitch"]', 'scales = ["Aero2Plant.D_t"]'), "grid.Aero2Plant.Jy.scales"),
    (("max_saturated_fraction = 0.05", "max_saturated_fraction = 2"), "max_saturated_fraction"),
    (("max_saturated_fraction = 0.05", "max_saturated_fraction = 0.05\nmax_oscillation = -0.001"),
     "margins.max_oscillation"),
    (("max_saturated_fraction = 0.05", "max_saturated_fraction = 0.05\nmax_oscillation = nan"),
     "margins.max_oscillation"),
    (("max_saturated_fraction = 0.05",
      'max_saturated_fraction = 0.05\nmax_oscillation = "2 counts"'), "margins.max_oscillation"),
    (("duration = 2.5", "duration = 1.0"), "steady_state_from"),
    (('"Aero2Plant.Jy"', '"Aero2Plant.Dy" = [1.0]\n"Aero2Plant.Jy"'), "one or two [grid] axes"),
    (("[grid]", '[monte_carlo]\ncount = 2\n[monte_carlo.parameters]\n"Aero2Plant.Jp" = '
               '{ distribution = "uniform", relative = 0.1 }\n[grid]'), "no [monte_carlo]"),
])
def test_bad_margin_study_fields(tmp_path, edit, named):
    assert edit[0] in TINY
    with pytest.raises(ConfigError, match=None) as info:
        load_study(write_study(tmp_path, TINY.replace(*edit)))
    assert named in str(info.value), info.value


def margins(fmu_dir: Path, out: Path, *files: Path, extra: tuple[str, ...] = ()) -> int:
    return main(["margins", *map(str, files), "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--no-progress", "--workers", "2", *extra])


@pytest.mark.parametrize("edit, named", [
    # IPBSMC has lambda_theta, PID does not: found when planning PID, before IPBSMC runs.
    (('"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
      '"IPBSMC.lambda_theta" = [2.89, 3.0]'), "IPBSMC.lambda_theta"),
    (('"Aero2Plant.D_t"', '"Aero2Plant.D_tt"'), "Aero2Plant.D_tt"),
    (('"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
      '"Aero2Plant.Fc_yaw" = [0.0, 0.01]'), "must include the nominal value 0.0029"),
    (('"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
      '"scenario.step" = [0.002, 3.0]'), "scenario.step"),
    (("factors = [0.01, 1.0, 1.1]", "factors = [0.01, 1.1]"), "must include the nominal value"),
    # Jy without the part of it that turns with pitch: at 0.5x no plant (Jy_pitch < Jy).
    (('[1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }', '[0.5, 1.0] }'), "Jy_pitch"),
    (("factors = [0.01, 1.0, 1.1]", "factors = [0.0, 1.0]"), "D_t = 0.0"),
    # A run whose steady error's window (from 1.5 s) holds its last sample alone, and one
    # whose window (to 1.798 s) holds no two periods of 5 Hz, the rule's fastest.
    (("duration = 2.5", "duration = 1.502"), "less than 0.4 s into the steady error's window"),
    (("duration = 2.5", "duration = 1.8"), "less than 0.4 s into the steady error's window"),
    (('"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
      '"Aero2Plant.theta_0" = { factors = [1.0, 2.0] }'), "factors cannot scale"),
    (('"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
      '"IPBSMC.phi" = { factors = [1.0, 2.0] }'), "(PID.fmu) has no parameter 'phi'"),
])
def test_margin_study_refused_before_any_run(fmu_dir, tmp_path, capsys, edit, named):
    assert edit[0] in TINY
    out = tmp_path / "out"
    assert margins(fmu_dir, out, write_study(tmp_path, TINY.replace(*edit))) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and named in err, err
    assert not list(out.rglob("runs.csv")) and not list(out.rglob("study.json"))


def test_a_later_part_that_cannot_write_leaves_no_file_of_the_earlier_ones(fmu_dir, tmp_path,
                                                                          capsys):
    first = write_study(tmp_path)
    second = write_study(tmp_path, TINY.replace('name = "tiny"', 'name = "tiny_b"'), "b.toml")
    out = tmp_path / "out"
    (out / "tiny_b" / "PID").mkdir(parents=True)
    (out / "tiny_b" / "PID" / "runs.csv").write_text("run_id\n0\n")
    assert margins(fmu_dir, out, first, second) == 2
    assert "a table is already there" in capsys.readouterr().err
    assert not (out / "tiny").exists()


def test_margins_refuses_a_study_without_margins(fmu_dir, tmp_path, capsys):
    text = TINY.replace("[margins]\nbound = 0.09\nmax_saturated_fraction = 0.05\n", "")
    assert margins(fmu_dir, tmp_path / "out", write_study(tmp_path, text)) == 2
    assert "not a margin study" in capsys.readouterr().err


# --- end to end -------------------------------------------------------------------------------


def expected_margins(table, criteria: MarginCriteria, axis: str, other: str,
                     other_nominal: float, nominal: float) -> tuple[float | None, float | None]:
    """The margin by its definition, from runs.csv alone: on the line other = nominal,
    the passing values reachable from the nominal value without crossing a failure."""
    line = sorted((float(v), criteria.passes(s, {k: table[k][i] for k in table if k not in ("status", "error")}))
                  for i, (v, s) in enumerate(zip(table[axis], table["status"]))
                  if math.isclose(table[other][i], other_nominal))
    xs = [v for v, _ in line]
    ok = dict(line)
    centre = int(np.argmin([abs(x - nominal) for x in xs]))
    if not ok[xs[centre]]:
        return None, None
    lo = hi = centre
    while lo > 0 and ok[xs[lo - 1]]:
        lo -= 1
    while hi < len(xs) - 1 and ok[xs[hi + 1]]:
        hi += 1
    return xs[lo], xs[hi]


def test_tiny_margin_study_end_to_end(fmu_dir, tmp_path, capsys):
    first = write_study(tmp_path)
    second = write_study(tmp_path, TINY.replace('name = "tiny"', 'name = "tiny_step"').replace(
        '"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }',
        '"scenario.step" = [0.002, 0.005]'), "tiny_step.toml")
    out = tmp_path / "out"
    assert margins(fmu_dir, out, first, second) == 0
    printed = capsys.readouterr().out
    assert "runs/s on 2 workers" in printed and "| tiny | Aero2Plant.D_t (x nominal)" in printed
    criteria = MarginCriteria(0.09, 0.05)
    with (out / "margins.csv").open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 2 * 2  # studies x controllers x axes
    for row in rows:
        folder = out / row["study"] / row["controller"]
        table = read_table(folder / "runs.csv")
        assert len(table["status"]) == 6 and set(table["status"]) == {"complete"}
        other = next(n for n in ("Aero2Plant.D_t", "Aero2Plant.Jy", "scenario.step")
                     if n != row["parameter"] and n in table)
        nominal = float(row["nominal"])
        other_nominal = {"Aero2Plant.D_t": 0.16743, "Aero2Plant.Jy": 0.0238,
                         "scenario.step": 0.002}[other]
        low, high = expected_margins(table, criteria, row["parameter"], other, other_nominal,
                                     nominal)
        assert row["low"] == ("" if low is None else repr(low))
        assert row["high"] == ("" if high is None else repr(high))
        assert (out / row["study"] / "region.png").stat().st_size > 0
        assert (out / row["study"] / "margins.md").is_file()
    # Without thrust (D_t x 0.01) the helicopter falls: the margin's low end is the nominal.
    d_t = [r for r in rows if r["parameter"] == "Aero2Plant.D_t"]
    assert all(r["passes_at_nominal"] == "True" and float(r["low"]) == pytest.approx(0.16743)
               and r["low_at_edge"] == "False" for r in d_t), d_t
    # The step column is the run's step: the 5 ms runs differ from the 2 ms ones.
    table = read_table(out / "tiny_step" / "IPBSMC" / "runs.csv")
    by_step = {s: table["theta.iae"][table["scenario.step"] == s] for s in (0.002, 0.005)}
    assert not np.allclose(by_step[0.002], by_step[0.005])
    # Resumed, nothing is left to run and the table is the same.
    before = (out / "margins.csv").read_text(encoding="utf-8")
    assert margins(fmu_dir, out, first, second, extra=("--resume",)) == 0
    assert "0 to run" in capsys.readouterr().out
    assert (out / "margins.csv").read_text(encoding="utf-8") == before


def test_study_command_runs_a_margin_study_alone(fmu_dir, tmp_path, capsys):
    text = TINY.replace('controllers = ["IPBSMC", "PID"]', 'controllers = ["SMC"]').replace(
        '"Aero2Plant.Jy" = { factors = [1.0, 1.2], scales = ["Aero2Plant.Jy_pitch"] }\n', "")
    out = tmp_path / "out"
    assert main(["study", str(write_study(tmp_path, text)), "--out", str(out), "--fmu-dir",
                 str(fmu_dir), "--no-progress", "--workers", "1"]) == 0
    assert len(read_table(out / "SMC" / "runs.csv")["status"]) == 3
    table = (out / "margins.md").read_text(encoding="utf-8")
    assert "| tiny | Aero2Plant.D_t (x nominal) | 0.1674 | 1x .. " in table, table
    assert (out / "region.png").stat().st_size > 0  # the 1-D sweep's line plot


def test_margin_study_on_a_dask_local_cluster_agrees_with_the_local_pool(fmu_dir, tmp_path):
    text = TINY.replace('controllers = ["IPBSMC", "PID"]', 'controllers = ["LQR"]')
    path = write_study(tmp_path, text)
    assert margins(fmu_dir, tmp_path / "pool", path) == 0
    assert margins(fmu_dir, tmp_path / "dask", path, extra=("--dask", "local")) == 0
    for name in ("margins.csv", "tiny/LQR/summary.json"):
        assert (tmp_path / "pool" / name).read_text() == (tmp_path / "dask" / name).read_text(), name


def test_a_study_of_several_controllers_records_invalid_draws_as_failed_runs(fmu_dir, tmp_path):
    # Monte Carlo draws that leave the valid plants fail as runs (as in a one-controller
    # study), where a grid value chosen so is refused before any run.
    text = """
name = "draws"
scenario = "short.toml"
duration = 0.4
controllers = ["PID"]
plot_metrics = []
[monte_carlo]
count = 6
seed = 2
[monte_carlo.parameters]
"Aero2Plant.Jy" = { distribution = "normal", mean = 0.0, std = 0.03 }
"""
    out = tmp_path / "out"
    assert main(["study", str(write_study(tmp_path, text, "draws.toml")), "--out", str(out),
                 "--fmu-dir", str(fmu_dir), "--no-progress", "--workers", "1"]) == 0
    table = read_table(out / "PID" / "runs.csv")
    rejected = table["Aero2Plant.Jy"] <= 0.0219  # not above the part that turns with pitch
    assert rejected.any() and (~rejected).any()
    assert [s == "failed" for s in table["status"]] == list(rejected)
