"""``python -m cosim compare``: every controller on the same runs, end to end, and the
passivity ablation (the controllers' laws are in tests/test_baselines.py)."""
from __future__ import annotations

import csv
import json
import re

import pytest

from cosim.cli import main
from cosim.scenarios import controllers
from cosim.scenarios.controllers import CONTROLLERS

BASELINES = tuple(c for c in CONTROLLERS if c != "IPBSMC")


@pytest.fixture
def two_tunings(tmp_path, monkeypatch):
    """A gains folder with three tunings of every controller: seed1 the shipped best, seed2
    and seed3 its first gain x 0.9 and x 1.1 (the best is seed1)."""
    folder = tmp_path / "gains"
    folder.mkdir()
    for name in CONTROLLERS:
        text = (controllers.GAINS_DIR / f"{name}_tuned.toml").read_text()
        (folder / f"{name}_tuned.toml").write_text(text)
        (folder / f"{name}_tuned_seed1.toml").write_text(text)
        key, value = re.search(r"^(\w+) = (\S+)$", text, re.M).groups()
        for seed, factor in ((2, 0.9), (3, 1.1)):
            (folder / f"{name}_tuned_seed{seed}.toml").write_text(
                text.replace(f"{key} = {value}", f"{key} = {float(value) * factor!r}"))
    monkeypatch.setattr(controllers, "GAINS_DIR", folder)
    return folder


def test_compare_gives_every_controller_and_tuning_the_same_runs(fmu_dir, two_tunings):
    """The fairness of compare: for every controller and every tuning the same noise level
    (calibrated once per case, on IPBSMC), the same seeds, the same plant draws, the same
    plant sensing and the same estimator (component, FMU and settings); the tunings differ
    in their gains alone."""
    import argparse

    from cosim.compare.comparison import case_noise, plan_case
    from cosim.master.system import DEFAULT_SYSTEM
    args = argparse.Namespace(duration=1.0, gains="tuned", tunings=2, system=DEFAULT_SYSTEM,
                              fmu_dir=fmu_dir, seeds=3)

    def conditions(task):
        s = task.scenario
        return (task.values, task.disturbance_std, s.disturbance.seed, s.plant_values,
                s.plant_set, s.estimator_values, s.estimator_start_values())

    for case in ("disturbed", "mismatch"):
        calm = case_noise(case, args)
        planned = {c: plan_case(case, c, args, calm) for c in ("IPBSMC", *BASELINES)}
        first = planned["IPBSMC"][0].tasks[0].scenario
        # a model override in [controller] is IPBSMC's alone; the estimator's model is not
        override = first.with_changes(controller_values={**first.controller_values, "Jp": 0.03},
                                      estimator_values={"method": "kalman"})
        assert override.estimator_start_values() == override.for_controller("PID").estimator_start_values()
        assert override.estimator_start_values()["Jp"] == 0.0232
        reference = [conditions(t) for t in planned["IPBSMC"][0].tasks]
        assert len(reference) == 3 and reference[0][1] is not None
        assert reference[0][4] == "aero2_hifi" and reference[0][5]["method"] == "levant"
        for controller, arms in planned.items():
            assert [arm.tuning for arm in arms] == [1, 2], controller
            assert [t.run_id for arm in arms for t in arm.tasks] == [0, 1, 2] * 2
            for arm in arms:
                assert [conditions(t) for t in arm.tasks] == reference, (controller, arm.tuning)
                spec = arm.prepared.spec
                assert spec.components[spec.estimator] == "Aero2Estimator", controller
            gains = [arm.tasks[0].scenario.controller_values for arm in arms]
            assert gains[0] != gains[1] and gains[0].keys() == gains[1].keys(), controller
        if case == "mismatch":
            assert len({t.scenario.plant_values["Jp"] for t in planned["PID"][1].tasks}) == 3


def test_compare_end_to_end(fmu_dir, tmp_path, capsys, monkeypatch):
    """Every controller, every case, two seeds, a short scenario, the best tuning alone: the
    table, the CSV with one row per case and controller, and the overlay plots; the same
    noise for all; one engine (one pool of workers) for the whole command."""
    from cosim.compare import comparison

    engines = []
    real = comparison.make_engine
    monkeypatch.setattr(comparison, "make_engine",
                        lambda *a, **k: engines.append(real(*a, **k)) or engines[-1])
    out = tmp_path / "compare"
    assert main(["compare", "--seeds", "2", "--duration", "1.0", "--gains", "tuned",
                 "--tunings", "1", "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-progress", "--workers", "2"]) == 0
    assert len(engines) == 1 and len(engines[0].payloads) == 4  # a system per controller
    printed = capsys.readouterr().out
    table = [line for line in printed.splitlines() if line.startswith(("case", "mismatch"))]
    assert table[0].split()[:3] == ["case", "controller", "runs"]
    assert any(line.split()[:3] == ["mismatch", "SMC", "2/2"] for line in table)
    assert max(len(line) for line in table) <= 100  # a terminal's width
    assert "| mismatch | SMC | best | 2/2 |" in (out / "compare.md").read_text()
    rows = (out / "compare.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 4
    for case in ("undisturbed", "disturbed", "mismatch"):
        for axis in ("theta", "psi"):
            assert (out / f"overlay_{case}_{axis}.png").stat().st_size > 0
    assert (out / "compare.md").read_text().startswith("| scenario | controller |")
    paired = [line for line in (out / "compare_paired.md").read_text().splitlines()
              if line.startswith("| ")][1:]
    assert len(paired) == 3 * 3  # PID, LQR, SMC against IPBSMC, run by run, per case
    assert all(f"| IPBSMC | 1 | {1 if row.startswith('| undisturbed') else 2} |" in row
               for row in paired)


def test_compare_with_two_tunings_per_controller(fmu_dir, two_tunings, tmp_path, capsys):
    """Two tunings of each of three controllers on two seeds: the tables give the spread
    between the tunings' means, compare_tunings.csv one row per tuning, and the paired
    cells pair every tuning of PID with every one of IPBSMC's (2 x 2) and the ablation's
    tuning k with IPBSMC's tuning k (2), in one Holm family."""
    out = tmp_path / "tunings"
    assert main(["compare", "--scenarios", "undisturbed", "disturbed", "--controllers", "IPBSMC",
                 "PID", "IPBSMC_no_passivity", "--seeds", "2", "--tunings", "2",
                 "--duration", "1.0", "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-progress", "--no-plots", "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    table = [line for line in printed.splitlines() if line.startswith(("case", "disturbed"))]
    assert "%" in table[1] and max(len(line) for line in table) <= 100
    assert "paired differences against IPBSMC are real" in printed
    markdown = (out / "compare.md").read_text()
    assert "| disturbed | PID | seed1, seed2 | 4/4 | " in markdown and "[± " in markdown
    with (out / "compare.csv").open() as handle:
        rows = {(r["scenario"], r["controller"]): r for r in csv.DictReader(handle)}
    assert len(rows) == 6 and rows[("disturbed", "PID")]["runs"] == "4"
    assert float(rows[("disturbed", "PID")]["RMSE theta (rad) tuning std"]) > 0
    with (out / "compare_tunings.csv").open() as handle:
        per_tuning = list(csv.DictReader(handle))
    assert [(r["controller"], r["tuning"]) for r in per_tuning if r["scenario"] == "disturbed"] == [
        ("IPBSMC", "seed1"), ("IPBSMC", "seed2"), ("PID", "seed1"), ("PID", "seed2"),
        ("IPBSMC_no_passivity", "seed1"), ("IPBSMC_no_passivity", "seed2")]
    pid = [r for r in per_tuning if r["scenario"] == "disturbed" and r["controller"] == "PID"]
    mean = float(rows[("disturbed", "PID")]["RMSE theta (rad) mean"])
    assert mean == pytest.approx(sum(float(r["RMSE theta (rad) mean"]) for r in pid) / 2)
    paired = (out / "compare_paired.md").read_text()
    assert "| disturbed | PID | IPBSMC | 4 | 8 | " in paired
    assert "| disturbed | IPBSMC_no_passivity | IPBSMC | 2 | 4 | " in paired
    assert "| undisturbed | PID | IPBSMC | 4 | 4 | " in paired
    report = json.loads((out / "compare_paired.json").read_text())
    assert report["family"] == 2 * 2 * 4  # cases x controllers x metrics
    ablation = next(c for c in report["cells"] if c["controller"] == "IPBSMC_no_passivity")
    assert [g["tunings"] for g in ablation["groups"]] == [["seed1", "seed1"], ["seed2", "seed2"]]


def test_compare_runs_the_passivity_ablation_on_its_trajectory(fmu_dir, tmp_path):
    """``IPBSMC_no_passivity`` is IPBSMC with its tuned gains and passivity_term = false: on
    the shipped passivity trajectory (fast pitch while yawing) it is a row of its own, the
    same noise and seed as IPBSMC's, and its yaw differs (the term acts, M' != 0)."""
    out = tmp_path / "ablation"
    assert main(["compare", "--scenarios", "passivity", "--controllers", "IPBSMC",
                 "IPBSMC_no_passivity", "SMC", "--seeds", "1", "--duration", "4.0", "--tunings", "1",
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots",
                 "--workers", "1"]) == 0
    with (out / "compare.csv").open() as handle:
        rows = {row["controller"]: row for row in csv.DictReader(handle)}
    assert set(rows) == {"IPBSMC", "IPBSMC_no_passivity", "SMC"}
    assert all(row["scenario"] == "passivity" and row["failed"] == "0" for row in rows.values())
    with_term, without = rows["IPBSMC"], rows["IPBSMC_no_passivity"]
    assert with_term["RMSE psi (rad) mean"] != without["RMSE psi (rad) mean"]


@pytest.mark.parametrize("options, named", [
    (["--tunings", "0"], "--tunings 0: must be 1 to 3"),
    (["--tunings", "4"], "--tunings 4: must be 1 to 3"),
    (["--controllers", "IPBSMC", "PID", "PID"], "--controllers: PID named more than once"),
])
def test_bad_compare_options_are_one_line(tmp_path, capsys, options, named):
    assert main(["compare", *options, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and named in err, err


def test_an_interrupted_compare_keeps_what_finished_and_resumes(fmu_dir, tmp_path, capsys):
    """Ctrl-C mid-way used to keep nothing: now every finished run is in runs.csv, and
    --resume runs only the rest, to the same tables as a comparison never interrupted."""
    import signal
    import subprocess
    import sys
    import time

    options = ["compare", "--scenarios", "disturbed", "--controllers", "IPBSMC", "PID",
               "--seeds", "4", "--duration", "1.0", "--tunings", "1", "--fmu-dir",
               str(fmu_dir), "--no-progress", "--no-plots", "--workers", "1"]
    out = tmp_path / "interrupted"
    master = subprocess.Popen([sys.executable, "-m", "cosim", *options, "--out", str(out)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 300  # a bound on a hung command; the wait is on the file
        while not ((out / "runs.csv").is_file()
                   and (out / "runs.csv").read_text().count("\n") >= 3):  # header + 2 runs
            assert master.poll() is None, master.communicate()
            assert time.monotonic() < end
            time.sleep(0.02)
        master.send_signal(signal.SIGINT)
        _, err = master.communicate(timeout=300)
    finally:
        if master.poll() is None:
            master.kill()
            master.communicate()
    assert master.returncode == 130 and "--resume" in err and "Traceback" not in err, err
    kept = (out / "runs.csv").read_text().count("\n") - 1
    assert 2 <= kept < 8 and not (out / "compare.csv").exists()
    assert main([*options, "--out", str(out)]) == 2  # refused: a table is there
    assert "--resume" in capsys.readouterr().err
    assert main([*options, "--out", str(out), "--resume"]) == 0
    assert (out / "runs.csv").read_text().count("\n") - 1 == 8  # the rest, once each
    fresh = tmp_path / "fresh"
    assert main([*options, "--out", str(fresh)]) == 0
    assert (out / "compare.csv").read_text() == (fresh / "compare.csv").read_text()
