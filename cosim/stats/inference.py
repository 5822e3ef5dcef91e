"""Inference on effects measured by co-simulation: is a mean difference larger than a floor,
for every tuning of the controllers, after correcting for the number of cells compared?

The unit of evidence is a **group**: the paired differences of one metric over the runs of
one pairing of tunings (run k of one arm against run k of the other, the same noise seed and
plant draw), e.g. IPBSMC tuned with optimiser seed 1 against its ablation with the same
gains, over noise seeds 1..N. An :class:`Effect` holds one group per pairing of tunings, so
that a difference must survive the tuner's seed as well as the noise's (an intersection-union
test: an outcome is shown only when every group shows it; its p-value is the largest of the
groups').

Each effect is tested against a **floor** (its smallest difference that matters: one
encoder count for an angle, a stated share for a voltage figure): ``above`` (mean > high
floor), ``below`` (mean < low floor), by one-sided t tests per group. A table of effects is
one family: the two-sided p-value of each effect, 2 min(p_above, p_below), is corrected by
Holm's step-down method over the family, and the interval shown for an effect is the
envelope of its groups' t intervals at the level Holm tests it at (alpha / (m - rank + 1)),
so an interval that clears the floor goes with a decided outcome.

A group of one run (a deterministic case: no noise seed varies) is exact: its difference is
the effect of that pairing, with no interval; a group with no finite pair decides nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

ALPHA = 0.05
"""Family-wise error rate of a table of effects (95 % confidence)."""
OUTCOMES = ("above", "below", "undecided")


def finite_pairs(values: Sequence[float], reference: Sequence[float]) -> np.ndarray:
    """``values - reference`` over the pairs where both are finite (a failed run drops its
    pair)."""
    a = np.asarray(values, dtype=float)
    b = np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples of different lengths: {a.shape} and {b.shape}")
    d = a - b
    return d[np.isfinite(d)]


def one_sided_p(differences: np.ndarray, threshold: float, alternative: str) -> float:
    """p-value of the one-sided t test of H0 mean <= threshold (``alternative = "greater"``)
    or mean >= threshold (``"less"``) over ``differences``. One value: 0 or 1 (exact); none:
    nan."""
    d = np.asarray(differences, dtype=float)
    if alternative not in ("greater", "less"):
        raise ValueError(f"alternative must be 'greater' or 'less', got {alternative!r}")
    sign = 1.0 if alternative == "greater" else -1.0
    if len(d) == 0:
        return math.nan
    excess = sign * (float(np.mean(d)) - threshold)
    spread = float(np.std(d, ddof=1)) if len(d) > 1 else 0.0
    if spread == 0.0:
        return 0.0 if excess > 0 else 1.0
    from scipy.stats import t

    return float(t.sf(excess / (spread / math.sqrt(len(d))), len(d) - 1))


def t_interval(differences: np.ndarray, confidence: float) -> tuple[float, float]:
    """Two-sided t interval of the mean of ``differences`` (the point itself for one value,
    nan for none)."""
    d = np.asarray(differences, dtype=float)
    if len(d) == 0:
        return math.nan, math.nan
    mean = float(np.mean(d))
    if len(d) == 1:
        return mean, mean
    from scipy.stats import t

    half = float(t.ppf(0.5 + confidence / 2, len(d) - 1) * np.std(d, ddof=1) / math.sqrt(len(d)))
    return mean - half, mean + half


@dataclass(frozen=True)
class Effect:
    """One effect: a group of paired differences per pairing of tunings, and its floors.

    Attributes
    ----------
    groups : tuple of numpy.ndarray
        Finite paired differences, one array per pairing of tunings.
    floor_low, floor_high : float
        The effect is ``above`` when its mean exceeds ``floor_high``, ``below`` when it is
        under ``floor_low`` (claims: both the same floor; a comparison: -count and +count).
    """

    groups: tuple[np.ndarray, ...]
    floor_low: float
    floor_high: float

    @property
    def mean(self) -> float:
        """The mean over the groups of each group's mean (every tuning weighs the same)."""
        means = [float(np.mean(g)) for g in self.groups if len(g)]
        return float(np.mean(means)) if means else math.nan

    @property
    def pairs(self) -> int:
        """Finite pairs in all groups."""
        return sum(len(g) for g in self.groups)

    def p_above(self) -> float:
        """p of H0 "some group's mean <= floor_high" (intersection-union: the largest)."""
        return _largest(one_sided_p(g, self.floor_high, "greater") for g in self.groups)

    def p_below(self) -> float:
        """p of H0 "some group's mean >= floor_low"."""
        return _largest(one_sided_p(g, self.floor_low, "less") for g in self.groups)

    def p_two_sided(self) -> float:
        """2 min(p_above, p_below), at most 1 (nan without evidence)."""
        p = min(self.p_above(), self.p_below())
        return min(1.0, 2.0 * p) if math.isfinite(p) else math.nan

    def envelope(self, confidence: float) -> tuple[float, float]:
        """The smallest interval that holds every group's t interval at ``confidence``."""
        bounds = [t_interval(g, confidence) for g in self.groups if len(g)]
        if not bounds:
            return math.nan, math.nan
        return min(low for low, _ in bounds), max(high for _, high in bounds)


def _largest(values) -> float:
    values = list(values)
    if not values or any(math.isnan(v) for v in values):
        return math.nan
    return max(values)


@dataclass(frozen=True)
class Decision:
    """An effect judged in its family."""

    outcome: str
    """``above``, ``below`` or ``undecided`` (:data:`OUTCOMES`)."""
    mean: float
    low: float
    high: float
    confidence: float
    """The level of ``low`` .. ``high``: 1 - alpha / (m - rank + 1), Holm's level for it."""
    p_adjusted: float
    """Holm-adjusted two-sided p (nan without evidence)."""
    pairs: int
    groups: int
    per_group: tuple[tuple[float, float, float], ...] = field(default=())
    """(mean, low, high) of each group at ``confidence``."""


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given (nan stays nan and counts
    towards the family's size)."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: (math.isnan(p_values[i]), p_values[i]))
    adjusted = [math.nan] * m
    running = 0.0
    for rank, i in enumerate(order):
        p = p_values[i]
        if math.isnan(p):
            continue
        running = max(running, min(1.0, (m - rank) * p))
        adjusted[i] = running
    return adjusted


def holm_confidences(p_values: Sequence[float], alpha: float = ALPHA) -> list[float]:
    """The confidence Holm tests each hypothesis at: 1 - alpha / (m - rank), rank from 0 in
    increasing p."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: (math.isnan(p_values[i]), p_values[i]))
    levels = [0.0] * m
    for rank, i in enumerate(order):
        levels[i] = 1.0 - alpha / (m - rank)
    return levels


def decide(effects: Sequence[Effect], alpha: float = ALPHA) -> list[Decision]:
    """Judge a family of effects: each outcome's evidence (every group agrees), Holm over the
    family, intervals at each effect's Holm level."""
    raw = [e.p_two_sided() for e in effects]
    adjusted = holm(raw)
    confidences = holm_confidences(raw, alpha)
    decisions = []
    for effect, p, confidence in zip(effects, adjusted, confidences):
        outcome = "undecided"
        if math.isfinite(p) and p <= alpha:
            outcome = "above" if effect.p_above() <= effect.p_below() else "below"
        low, high = effect.envelope(confidence)
        per_group = tuple((float(np.mean(g)), *t_interval(g, confidence))
                          for g in effect.groups if len(g))
        decisions.append(Decision(outcome, effect.mean, low, high, confidence, p,
                                  effect.pairs, len(effect.groups), per_group))
    return decisions
