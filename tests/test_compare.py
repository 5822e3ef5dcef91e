"""``python -m cosim compare``: every controller on the same runs, end to end, and the
passivity ablation (the controllers' laws are in tests/test_baselines.py)."""
from __future__ import annotations

import csv

from cosim.cli import main
from cosim.scenarios.controllers import CONTROLLERS

BASELINES = tuple(c for c in CONTROLLERS if c != "IPBSMC")


def test_compare_gives_every_controller_the_same_runs(fmu_dir):
    """The fairness of compare: for every controller the same noise level (calibrated on
    IPBSMC), the same seeds, the same plant draws, the same plant sensing and the same
    estimator (component, FMU and settings)."""
    import argparse

    from cosim.compare.comparison import plan_case
    from cosim.master.system import DEFAULT_SYSTEM
    args = argparse.Namespace(duration=1.0, gains="tuned", system=DEFAULT_SYSTEM,
                              fmu_dir=fmu_dir, seeds=3)

    def conditions(task):
        s = task.scenario
        return (task.values, task.disturbance_std, s.disturbance.seed, s.plant_values,
                s.plant_set, s.estimator_values, s.estimator_start_values())

    for case in ("disturbed", "mismatch"):
        planned = {c: plan_case(case, c, args) for c in ("IPBSMC", *BASELINES)}
        # a model override in [controller] is IPBSMC's alone; the estimator's model is not
        override = planned["IPBSMC"][1][0].scenario.with_changes(
            controller_values={**planned["IPBSMC"][1][0].scenario.controller_values, "Jp": 0.03},
            estimator_values={"method": "kalman"})
        assert override.estimator_start_values() == override.for_controller("PID").estimator_start_values()
        assert override.estimator_start_values()["Jp"] == 0.0232
        plans = {c: tasks for c, (_, tasks) in planned.items()}
        reference = [conditions(t) for t in plans["IPBSMC"]]
        assert len(reference) == 3 and reference[0][1] is not None
        assert reference[0][4] == "aero2_hifi" and reference[0][5]["method"] == "levant"
        for controller, (prepared, tasks) in planned.items():
            assert [conditions(t) for t in tasks] == reference, controller
            spec = prepared.spec
            assert spec.components[spec.estimator] == "Aero2Estimator", controller
        if case == "mismatch":
            assert len({t.scenario.plant_values["Jp"] for t in plans["PID"]}) == 3


def test_compare_end_to_end(fmu_dir, tmp_path, capsys):
    """Every controller, every case, two seeds, a short scenario: the table, the CSV with
    one row per case and controller, and the overlay plots; the same noise for all."""
    out = tmp_path / "compare"
    assert main(["compare", "--seeds", "2", "--duration", "1.0", "--gains", "tuned",
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                 "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    table = [line for line in printed.splitlines() if line.startswith(("case", "mismatch"))]
    assert table[0].split()[:3] == ["case", "controller", "runs"]
    assert any(line.split()[:3] == ["mismatch", "SMC", "2/2"] for line in table)
    assert max(len(line) for line in table) <= 100  # a terminal's width
    assert "| mismatch | SMC | 2/2 |" in (out / "compare.md").read_text()
    rows = (out / "compare.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 4
    for case in ("undisturbed", "disturbed", "mismatch"):
        for axis in ("theta", "psi"):
            assert (out / f"overlay_{case}_{axis}.png").stat().st_size > 0
    assert (out / "compare.md").read_text().startswith("| scenario | controller |")
    paired = (out / "compare_paired.md").read_text().splitlines()
    assert len(paired) == 2 + 3 * 3  # PID, LQR, SMC against IPBSMC, run by run, per case
    assert all(f"| IPBSMC | {1 if row.startswith('| undisturbed') else 2} |" in row
               for row in paired[2:])


def test_compare_runs_the_passivity_ablation_on_its_trajectory(fmu_dir, tmp_path):
    """``IPBSMC_no_passivity`` is IPBSMC with its tuned gains and passivity_term = false: on
    the shipped passivity trajectory (fast pitch while yawing) it is a row of its own, the
    same noise and seed as IPBSMC's, and its yaw differs (the term acts, M' != 0)."""
    out = tmp_path / "ablation"
    assert main(["compare", "--scenarios", "passivity", "--controllers", "IPBSMC",
                 "IPBSMC_no_passivity", "SMC", "--seeds", "1", "--duration", "4.0",
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots",
                 "--workers", "1"]) == 0
    with (out / "compare.csv").open() as handle:
        rows = {row["controller"]: row for row in csv.DictReader(handle)}
    assert set(rows) == {"IPBSMC", "IPBSMC_no_passivity", "SMC"}
    assert all(row["scenario"] == "passivity" and row["failed"] == "0" for row in rows.values())
    with_term, without = rows["IPBSMC"], rows["IPBSMC_no_passivity"]
    assert with_term["RMSE psi (rad) mean"] != without["RMSE psi (rad) mean"]
