"""Paired comparisons (issue 14, item 5) against hand-computed t intervals."""
from __future__ import annotations

import math

import numpy as np

from cosim.compare.paired import compare_paired, encoder_counts, paired_difference
from cosim.studies.worker import RunOutcome


def test_paired_t_interval_by_hand():
    """Differences 1, 2, 3, 4: mean 2.5, sample sd 1.290994, se 0.645497, t(0.975, 3) =
    3.182446: half-width 2.054260, interval [0.445740, 4.554260]. With a count of 0.4 it is
    real (the whole interval a count or more from 0); with a count of 1 it is not (it
    reaches below one count, though it excludes 0); the same negated, likewise."""
    d = paired_difference(np.array([1.0, 2.0, 3.0, 4.0]) + 10.0, np.full(4, 10.0), count=0.4)
    assert d.mean == 2.5 and d.pairs == 4
    assert math.isclose(d.low, 0.445740, abs_tol=1e-6) and math.isclose(d.high, 4.554260, abs_tol=1e-6)
    assert d.excludes_zero and d.real
    wider_count = paired_difference(np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(4), count=1.0)
    assert wider_count.excludes_zero and not wider_count.real
    assert paired_difference(-np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(4), count=0.4).real


def test_an_interval_across_zero_or_one_pair_is_not_real():
    across = paired_difference(np.array([1.0, -1.0, 2.0, -2.0]), np.zeros(4), count=1e-6)
    assert not across.excludes_zero and not across.real
    single = paired_difference(np.array([5.0]), np.array([1.0]), count=1.0)
    assert single.mean == 4.0 and math.isnan(single.low) and not single.real
    assert not paired_difference(np.array([5.0, 6.0]), np.zeros(2), count=math.nan).real


def test_runs_are_paired_by_id_and_only_complete_ones_count():
    """Run 3 failed for one controller: the pairs are runs 1 and 2, matched by id whatever
    their order; counts: 2 pi / 2880 = 2.18 mrad pitch, 2 pi / 4096 = 1.53 mrad yaw."""
    counts = encoder_counts(2880, 4096)
    assert math.isclose(counts["theta"], 2.1817e-3, rel_tol=1e-4)
    assert math.isclose(counts["psi"], 1.5340e-3, rel_tol=1e-4)

    def outcome(run_id, value, status="complete"):
        metrics = {m: value for m in ("theta.steady_state_band", "psi.steady_state_band",
                                      "theta.rmse", "psi.rmse")}
        return RunOutcome(run_id, {}, status, metrics=metrics)

    mine = [outcome(2, 0.05), outcome(1, 0.04), outcome(3, 9.0, "failed")]
    theirs = [outcome(1, 0.01), outcome(2, 0.01), outcome(3, 0.01)]
    diffs = compare_paired(mine, theirs, counts)
    steady = diffs["steady |e| theta (rad)"]
    assert steady.pairs == 2 and math.isclose(steady.mean, 0.035)
