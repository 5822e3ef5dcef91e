"""Tuning over several optimiser seeds: each seed its own full run, the spread over them
computed as stated (checked against the seeds' own tune.json), the best of all kept."""
from __future__ import annotations

import json
import statistics

import pytest

from cosim.cli import main
from cosim.studies.tune_seeds import format_spread, spread

SHORT_TUNE = """
name = "short_tune"
scenario = "realistic"
duration = 0.6
[parameters]
"IPBSMC.lambda_theta" = { low = 0.5, high = 12.0 }
"IPBSMC.gamma_theta" = { low = 0.0, high = 0.06 }
[optimizer]
maxiter = 1
population = 5
seed = 4
"""


def test_spread_by_hand():
    runs = [(1, {"best_objective": 2.0, "start_objective": 3.0, "evaluations": 10,
                 "best": {"C.k": 1.0}}),
            (2, {"best_objective": 1.0, "start_objective": 3.0, "evaluations": 10,
                 "best": {"C.k": 3.0}})]
    report = spread(runs)
    assert report["best_seed"] == 2
    assert report["objective"] == {"min": 1.0, "max": 2.0, "mean": 1.5,
                                   "std": pytest.approx(0.7071067811865476)}
    assert report["gains"]["C.k"]["mean"] == 2.0
    assert "47.1%" in format_spread("t", report)  # 0.7071 / 1.5


def test_tuning_over_three_optimiser_seeds(fmu_dir, tmp_path, capsys):
    path = tmp_path / "short_tune.toml"
    path.write_text(SHORT_TUNE)
    out = tmp_path / "tune"
    assert main(["tune", str(path), "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-progress",
                 "--no-plots", "--workers", "2", "--optimizer-seeds", "3"]) == 0
    per_seed = {k: json.loads((out / f"seed_{k}" / "tune.json").read_text()) for k in (4, 5, 6)}
    assert all(r["evaluations"] == 10 for r in per_seed.values())  # (maxiter + 1) x population
    report = json.loads((out / "seeds.json").read_text())
    objectives = [per_seed[k]["best_objective"] for k in (4, 5, 6)]
    assert [s["seed"] for s in report["seeds"]] == [4, 5, 6]
    assert report["objective"]["std"] == pytest.approx(statistics.stdev(objectives))
    best = min(per_seed, key=lambda k: per_seed[k]["best_objective"])
    assert report["best_seed"] == best
    first, rest = (out / "best_gains.toml").read_text().split("\n", 1)
    assert first.startswith("# The best of optimiser seeds 4, 5, 6") and f"seed {best}" in first
    assert rest == (out / f"seed_{best}" / "best_gains.toml").read_text()
    header = (out / "seed_5" / "best_gains.toml").read_text()
    assert "--optimizer-seeds 3', optimiser seed 5, on scenario 'realistic'" in header
    assert "J = 1 IAE (+ 1000 (1 + sat) if saturated)" in header
    # Different seeds search differently (their initial Latin hypercubes differ).
    assert len({json.dumps(r["best"], sort_keys=True) for r in per_seed.values()}) > 1
    assert "over 3 seeds" in capsys.readouterr().out


def test_optimizer_seeds_must_be_positive(tmp_path, capsys):
    path = tmp_path / "short_tune.toml"
    path.write_text(SHORT_TUNE)
    assert main(["tune", str(path), "--optimizer-seeds", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--optimizer-seeds 0" in capsys.readouterr().err


def test_an_occupied_seed_folder_is_refused_before_any_seed_runs(tmp_path, capsys):
    path = tmp_path / "short_tune.toml"
    path.write_text(SHORT_TUNE)
    (tmp_path / "tune" / "seed_5").mkdir(parents=True)
    (tmp_path / "tune" / "seed_5" / "history.csv").write_text("run_id\n0\n")
    assert main(["tune", str(path), "--optimizer-seeds", "2", "--out", str(tmp_path / "tune")]) == 2
    assert "seed_5/history.csv: a table is already there" in capsys.readouterr().err
    assert not (tmp_path / "tune" / "seed_4").exists()


def test_a_tuning_whose_every_run_fails_writes_no_gains(fmu_dir, tmp_path, capsys):
    """Bounds the controller refuses (a negative surface slope): exit 1 with one line, no
    best_gains.toml (it used to be written, with lambda_theta = -1, and exit 0)."""
    path = tmp_path / "short_tune.toml"
    path.write_text(SHORT_TUNE.replace("{ low = 0.5, high = 12.0 }", "{ low = -2.0, high = -1.0 }"))
    out = tmp_path / "tune"
    assert main(["tune", str(path), "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-progress",
                 "--no-plots", "--workers", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert "every one of the 10 evaluations failed" in err[-1] and "history.csv" in err[-1]
    assert not (out / "best_gains.toml").exists()
