"""cosim.stats.inference on data with known answers: the t tests and intervals against
scipy's, Holm's correction by hand, the intersection-union rule over tunings, and the error
rate of the decisions when the true effect sits on the floor."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from cosim.stats.inference import (Effect, decide, finite_pairs, holm, holm_confidences,
                                   one_sided_p, t_interval)


def test_one_sided_p_is_scipys_t_test_against_the_floor():
    rng = np.random.default_rng(3)
    d = rng.normal(0.4, 1.0, 15)
    for floor in (-0.5, 0.0, 0.3, 1.0):
        greater = stats.ttest_1samp(d, floor, alternative="greater").pvalue
        less = stats.ttest_1samp(d, floor, alternative="less").pvalue
        assert one_sided_p(d, floor, "greater") == pytest.approx(greater, rel=1e-12)
        assert one_sided_p(d, floor, "less") == pytest.approx(less, rel=1e-12)


def test_t_interval_is_scipys():
    d = np.array([0.1, 0.4, -0.2, 0.3, 0.25, 0.05])
    low, high = t_interval(d, 0.9)
    expected = stats.t.interval(0.9, len(d) - 1, loc=d.mean(), scale=stats.sem(d))
    assert (low, high) == pytest.approx(expected, rel=1e-12)


def test_exact_groups_and_empty_ones():
    # one run (no noise seed varies) is exact; no finite pair decides nothing
    assert one_sided_p(np.array([0.2]), 0.1, "greater") == 0.0
    assert one_sided_p(np.array([0.05]), 0.1, "greater") == 1.0
    assert one_sided_p(np.array([0.3, 0.3, 0.3]), 0.1, "less") == 1.0
    assert math.isnan(one_sided_p(np.array([]), 0.0, "greater"))
    assert t_interval(np.array([0.2]), 0.95) == (0.2, 0.2)
    assert finite_pairs([1.0, np.nan, 3.0], [0.5, 1.0, np.inf]).tolist() == [0.5]
    with pytest.raises(ValueError):
        finite_pairs([1.0], [1.0, 2.0])


def test_holm_by_hand():
    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> monotone 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    adjusted = holm([0.01, math.nan])
    assert adjusted[0] == pytest.approx(0.02) and math.isnan(adjusted[1])
    assert holm_confidences([0.01, 0.04, 0.03, 0.005]) == pytest.approx(
        [1 - 0.05 / 3, 1 - 0.05 / 1, 1 - 0.05 / 2, 1 - 0.05 / 4])


def test_an_effect_must_hold_for_every_tuning():
    clear = np.array([1.0, 1.1, 0.9, 1.05, 0.95])
    none = np.array([0.1, -0.1, 0.05, -0.05, 0.0])
    both = Effect((clear, clear + 0.2), 0.0, 0.0)
    one = Effect((clear, none), 0.0, 0.0)
    [d_both, d_one] = decide([both, one])
    assert d_both.outcome == "above" and d_both.low > 0
    assert d_one.outcome == "undecided" and d_one.low < 0 < d_one.high
    assert d_one.mean == pytest.approx((clear.mean() + none.mean()) / 2)
    assert d_both.groups == 2 and d_both.pairs == 10 and len(d_both.per_group) == 2
    below = decide([Effect((none - 1.0,), 0.0, 0.0)])[0]
    assert below.outcome == "below" and below.high < 0


def test_a_difference_within_the_floors_is_neither_above_nor_below():
    d = np.array([0.1, 0.12, 0.09, 0.11, 0.1, 0.1])
    [decision] = decide([Effect((d,), -0.5, 0.5)])
    assert decision.outcome == "undecided"
    [decision] = decide([Effect((d,), -0.05, 0.05)])
    assert decision.outcome == "above"


def test_holm_turns_a_marginal_cell_undecided_in_a_large_family():
    rng = np.random.default_rng(7)
    marginal = rng.normal(0.0, 1.0, 12)
    marginal = (marginal - marginal.mean()) / marginal.std(ddof=1) + 0.75  # t = 2.6: p = 0.025
    alone = decide([Effect((marginal,), 0.0, 0.0)])[0]
    among = decide([Effect((marginal,), 0.0, 0.0)]
                   + [Effect((rng.normal(0, 1, 12),), 0.0, 0.0) for _ in range(9)])[0]
    assert alone.outcome == "above"
    assert among.outcome == "undecided"
    assert among.confidence > alone.confidence
    assert among.high - among.low > alone.high - alone.low


def test_decisions_on_the_floor_err_at_most_alpha():
    # the true mean exactly on the floor: 'above' is a false claim; at most 5 % of families
    # of 3 effects may make one
    rng = np.random.default_rng(11)
    wrong = 0
    trials = 600
    for _ in range(trials):
        effects = [Effect(tuple(rng.normal(0.2, 1.0, 10) for _ in range(2)), 0.2, 0.2)
                   for _ in range(3)]
        wrong += any(d.outcome == "above" for d in decide(effects))
    assert wrong / trials <= 0.05
