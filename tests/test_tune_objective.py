"""The tuning objective (cosim.studies.tune.Objective): its steady-state term on a synthetic
outcome, the ``[objective]`` keys of a tune file, and the mistakes refused in one line."""
from __future__ import annotations

import math

import pytest

from cosim.cli import main
from cosim.studies.tune import FAILED_OBJECTIVE, Objective, load_tune
from cosim.studies.worker import RunOutcome

METRICS = {"theta.iae": 0.2, "psi.iae": 0.1, "theta.steady_state_band": 0.004,
           "psi.steady_state_band": 0.006, "Vp.effort": 300.0, "Vy.effort": 500.0,
           "Vp.total_variation": 2000.0, "Vy.total_variation": 4000.0,
           "Vp.saturated_fraction": 0.0, "Vy.saturated_fraction": 0.0}

TUNE = """
name = "steady_tune"
scenario = "realistic"
duration = 20.0
[parameters]
"IPBSMC.lambda_theta" = { low = 0.5, high = 12.0 }
[objective]
iae = 1.0
steady = 10.0
effort = 1e-5
"""


def outcome(**changes: float) -> RunOutcome:
    return RunOutcome(0, {}, "complete", metrics={**METRICS, **changes})


def test_the_steady_term_by_hand():
    """1 x (0.2 + 0.1) + 10 x (0.004 + 0.006) + 1e-5 x 800 + 1e-5 x 6000 = 0.468; without the
    steady weight 0.368; a saturated run adds 1000 (1 + 0.01)."""
    objective = Objective(iae=1.0, steady=10.0, effort=1e-5, total_variation=1e-5)
    assert objective(outcome()) == pytest.approx(0.3 + 0.1 + 0.008 + 0.06)
    assert Objective(effort=1e-5, total_variation=1e-5)(outcome()) == pytest.approx(0.368)
    assert objective(outcome(**{"Vy.saturated_fraction": 0.01})) == pytest.approx(0.468 + 1010.0)
    # an empty steady window (nan) fails a run only where the steady error is weighed
    empty = outcome(**{"theta.steady_state_band": math.nan})
    assert objective(empty) == FAILED_OBJECTIVE
    assert Objective()(empty) == pytest.approx(0.3)
    assert "10 steady" in objective.describe()


def test_a_tune_file_weighs_the_steady_error(tmp_path):
    path = tmp_path / "steady_tune.toml"
    path.write_text(TUNE)
    spec = load_tune(path)
    assert spec.objective == Objective(iae=1.0, steady=10.0, effort=1e-5)
    assert spec.scenario.duration == 20.0 and spec.scenario.metrics.steady_state_from == 10.0


def test_every_shipped_tune_file_has_the_same_objective_with_a_steady_window():
    specs = [load_tune(f"tune_{name}") for name in ("ipbsmc", "pid", "lqr", "smc")]
    assert {s.objective for s in specs} == {Objective(1.0, 10.0, 1e-5, 1e-5, 1000.0)}
    assert {(s.maxiter + 1) * s.population for s in specs} == {264}
    assert all(s.scenario.metrics.steady_state_from < s.scenario.duration for s in specs)


@pytest.mark.parametrize("edit, named", [
    (("steady = 10.0", "stedy = 10.0"), "unknown field 'objective.stedy'"),
    (("steady = 10.0", "steady = -1.0"), "'objective.steady' must be >= 0"),
    (("duration = 20.0", "duration = 10.0"), "'objective.steady': the steady window is empty"),
    # these were taken: a J of inf or nan for every run; a MemoryError after 4.9 GB
    (("iae = 1.0", "iae = inf"), "'objective.iae' must be >= 0 and finite"),
    (("effort = 1e-5", "effort = 1e-5\n[optimizer]\npopulation = 100000000"),
     "more than the 1,000,000 a study may have"),
])
def test_a_bad_objective_is_one_line_naming_the_file_and_key(tmp_path, capsys, edit, named):
    path = tmp_path / "steady_tune.toml"
    path.write_text(TUNE.replace(*edit))
    assert main(["tune", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and named in err and str(path) in err, err


@pytest.mark.parametrize("seeds", ["0", "101", "1" + "0" * 400])
def test_optimizer_seeds_beyond_the_limit_are_one_line(tmp_path, capsys, seeds):
    """401 digits ran until killed."""
    path = tmp_path / "steady_tune.toml"
    path.write_text(TUNE)
    assert main(["tune", str(path), "--optimizer-seeds", seeds, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--optimizer-seeds" in err and len(err) < 200, err
