"""Paired comparisons over tunings (issue 22, item 4): the groups of each cell are the
pairings of the two controllers' tunings (every one with every one; k with k for an
ablation of the reference), run by run, floored at one encoder count, judged as one family
(Holm) by cosim.stats.inference; outcomes with known values give the expected decisions."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.compare.paired import encoder_counts, paired_cells, pairings, write_paired
from cosim.stats.inference import decide
from cosim.studies.worker import RunOutcome

COUNTS = encoder_counts(2880, 4096)  # 2.18 mrad pitch, 1.53 mrad yaw
NOISE = np.array([0.1, -0.2, 0.15, -0.05, 0.0]) * 1e-4  # rad, the same over the seeds
METRICS = ("theta.steady_state_band", "psi.steady_state_band", "theta.rmse", "psi.rmse")


def arm(values: tuple[float, float, float, float], noise: float,
        failed: tuple[int, ...] = ()) -> list[RunOutcome]:
    """Five runs of one tuning: each metric its value plus ``noise`` x the seed's noise."""
    return [RunOutcome(k, {}, "failed" if k in failed else "complete",
                       metrics={m: v + noise * NOISE[k] for m, v in zip(METRICS, values)})
            for k in range(len(NOISE))]


def test_encoder_counts():
    assert math.isclose(COUNTS["theta"], 2.1817e-3, rel_tol=1e-4)
    assert math.isclose(COUNTS["psi"], 1.5340e-3, rel_tol=1e-4)
    assert math.isnan(encoder_counts(0, 4096)["theta"])


def test_which_tunings_are_paired():
    seeds = ["seed1", "seed2", "seed3"]
    assert len(pairings("PID", "IPBSMC", seeds, seeds)) == 9
    assert pairings("IPBSMC_no_passivity", "IPBSMC", seeds, seeds) == [
        ("seed1", "seed1"), ("seed2", "seed2"), ("seed3", "seed3")]
    assert pairings("PID", "IPBSMC", ["default"], ["default"]) == [("default", "default")]


def test_cells_from_known_outcomes_give_the_expected_decisions(tmp_path):
    """PID - IPBSMC by pairing (PID's tuning, IPBSMC's), with IPBSMC's steady theta 10 mrad
    on seed1 and 20 on seed2, PID's 5 and 15: -5, -15, +5, -5 mrad: the tuner's seed flips
    the sign, undecided; with PID's seed2 at 4 mrad, -5, -15, -6, -16: below (a count is
    2.18 mrad). Steady psi -3, -3, -1, -1 mrad: two pairings within a count (1.53):
    undecided. RMSE theta +1 mrad everywhere, within a count: undecided; RMSE psi +3 mrad:
    above. The ablation is +3 mrad on steady theta k with k: above (every one with every
    one would give -7 and +13 too)."""
    runs = {
        "IPBSMC": {"seed1": arm((0.010, 0.020, 0.015, 0.015), 1.0),
                   "seed2": arm((0.020, 0.020, 0.015, 0.015), -1.0)},
        "PID": {"seed1": arm((0.005, 0.017, 0.016, 0.018), 2.0, failed=(2,)),
                "seed2": arm((0.015, 0.019, 0.016, 0.018), 0.5)},
        "IPBSMC_no_passivity": {"seed1": arm((0.013, 0.020, 0.015, 0.015), -2.0),
                                "seed2": arm((0.023, 0.020, 0.015, 0.015), 1.5)},
    }
    cells = paired_cells("disturbed", runs, "IPBSMC", COUNTS)
    assert [(c.controller, c.metric) for c in cells][:4] == [
        ("PID", "steady |e| theta (rad)"), ("PID", "steady |e| psi (rad)"),
        ("PID", "RMSE theta (rad)"), ("PID", "RMSE psi (rad)")]
    pid_theta = cells[0]
    assert pid_theta.pairings == (("seed1", "seed1"), ("seed1", "seed2"),
                                  ("seed2", "seed1"), ("seed2", "seed2"))
    assert [len(g) for g in pid_theta.effect.groups] == [4, 4, 5, 5]  # PID seed1's run 2 failed
    assert [float(np.mean(g)) for g in pid_theta.effect.groups] == pytest.approx(
        [-0.005, -0.015, 0.005, -0.005], abs=1e-4)
    assert (pid_theta.effect.floor_low, pid_theta.effect.floor_high) == (-COUNTS["theta"], COUNTS["theta"])
    decisions = decide([c.effect for c in cells])
    outcomes = {(c.controller, c.metric): d.outcome for c, d in zip(cells, decisions)}
    assert outcomes == {
        ("PID", "steady |e| theta (rad)"): "undecided", ("PID", "steady |e| psi (rad)"): "undecided",
        ("PID", "RMSE theta (rad)"): "undecided", ("PID", "RMSE psi (rad)"): "above",
        ("IPBSMC_no_passivity", "steady |e| theta (rad)"): "above",
        ("IPBSMC_no_passivity", "steady |e| psi (rad)"): "undecided",
        ("IPBSMC_no_passivity", "RMSE theta (rad)"): "undecided",
        ("IPBSMC_no_passivity", "RMSE psi (rad)"): "undecided"}
    assert cells[4].pairings == (("seed1", "seed1"), ("seed2", "seed2"))

    runs["PID"]["seed2"] = arm((0.004, 0.019, 0.016, 0.018), 0.5)
    cells = paired_cells("disturbed", runs, "IPBSMC", COUNTS)
    decisions = write_paired(cells, tmp_path)
    assert decisions[0].outcome == "below" and decisions[0].high < -COUNTS["theta"]
    assert decisions[0].mean == pytest.approx(np.mean([-0.005, -0.015, -0.006, -0.016]), abs=1e-5)
    report = json.loads((tmp_path / "compare_paired.json").read_text())
    assert report["family"] == len(cells) == 8 and report["alpha"] == 0.05
    first = report["cells"][0]
    assert first["real"] and first["outcome"] == "below" and first["against"] == "IPBSMC"
    assert first["floor"] == pytest.approx(COUNTS["theta"])
    assert [g["tunings"] for g in first["groups"]][1] == ["seed1", "seed2"]
    assert [g["pairs"] for g in first["groups"]] == [4, 4, 5, 5]
    assert all(g["low"] <= g["mean"] <= g["high"] for g in first["groups"])
    assert [c["real"] for c in report["cells"]] == [d.outcome in ("above", "below") for d in decisions]
    table = (tmp_path / "compare_paired.md").read_text().splitlines()
    assert table[0].startswith("| scenario | controller | against | pairings | pairs |")
    assert table[2].startswith("| disturbed | PID | IPBSMC | 4 | 18 | ") and "below *" in table[2]
    assert table[3].startswith("| disturbed | IPBSMC_no_passivity | IPBSMC | 2 | 10 | ")
    assert "3 of 8 cells are real" in table[-1]


def test_no_count_no_floor_and_one_run_is_exact():
    """An exact angle (no encoder) decides nothing however clear; a case with one run per
    tuning has exact groups: decided when every pairing clears the count, the interval the
    range of the pairings."""
    one = {"IPBSMC": {"seed1": arm((0.010,) * 4, 0.0)[:1], "seed2": arm((0.012,) * 4, 0.0)[:1]},
           "PID": {"seed1": arm((0.004,) * 4, 0.0)[:1], "seed2": arm((0.005,) * 4, 0.0)[:1]}}
    exact = paired_cells("undisturbed", one, "IPBSMC", {"theta": math.nan, "psi": COUNTS["psi"]})
    decisions = decide([c.effect for c in exact])
    assert decisions[0].outcome == "undecided"  # theta: no count
    assert decisions[1].outcome == "below"  # psi: -6, -8, -5, -7 mrad, exact
    assert (decisions[1].low, decisions[1].high) == pytest.approx((-0.008, -0.005))
