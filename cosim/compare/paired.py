"""Paired comparisons: each controller against a reference one on the same runs (the same
noise seeds and plant draws, run k against run k), with a 95 % confidence interval of the
mean difference from the paired t distribution, and whether the difference is one the
Aero 2 could see (at least one encoder count of the plant: 2 pi / counts rad).

A difference is called *real* when its whole interval lies at least one count from 0: one
whose interval reaches below a count may be smaller than what one encoder reading resolves,
however many seeds agree on its sign. (Each cell is its own 95 % interval: among many
cells, some will exclude 0 by chance.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.studies.worker import RunOutcome

CONFIDENCE = 0.95
PAIRED_METRICS = (
    # (label, flat metric, axis whose encoder count resolves it)
    ("steady |e| theta (rad)", "theta.steady_state_band", "theta"),
    ("steady |e| psi (rad)", "psi.steady_state_band", "psi"),
    ("RMSE theta (rad)", "theta.rmse", "theta"),
    ("RMSE psi (rad)", "psi.rmse", "psi"),
)


@dataclass(frozen=True)
class PairedDifference:
    """Mean of (controller - reference) over the paired runs, its interval and verdicts."""

    mean: float
    low: float
    high: float
    pairs: int
    count: float
    """rad: one encoder count of the axis (nan: exact angles, no count to compare with)."""

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0 or self.high < 0

    @property
    def real(self) -> bool:
        """The whole interval at least one encoder count from 0 (never without counts)."""
        return math.isfinite(self.count) and (self.low >= self.count or self.high <= -self.count)


def paired_difference(values: np.ndarray, reference: np.ndarray, count: float) -> PairedDifference:
    """The paired difference of two equal-length samples (run k with run k)."""
    d = np.asarray(values, dtype=float) - np.asarray(reference, dtype=float)
    n = len(d)
    mean = float(np.mean(d)) if n else math.nan
    if n < 2:
        return PairedDifference(mean, math.nan, math.nan, n, count)
    from scipy.stats import t

    half = float(t.ppf(0.5 + CONFIDENCE / 2, n - 1) * np.std(d, ddof=1) / math.sqrt(n))
    return PairedDifference(mean, mean - half, mean + half, n, count)


def compare_paired(outcomes: list[RunOutcome], reference: list[RunOutcome],
                   counts: dict[str, float]) -> dict[str, PairedDifference]:
    """Every metric of :data:`PAIRED_METRICS`, over the runs complete in both (by run id)."""
    mine = {o.run_id: o for o in outcomes if o.status == "complete"}
    theirs = {o.run_id: o for o in reference if o.status == "complete"}
    ids = sorted(set(mine) & set(theirs))
    return {label: paired_difference(np.array([mine[i].metrics[metric] for i in ids]),
                                     np.array([theirs[i].metrics[metric] for i in ids]),
                                     counts[axis])
            for label, metric, axis in PAIRED_METRICS}


def encoder_counts(counts_pitch: int, counts_yaw: int) -> dict[str, float]:
    """One count per axis, rad (nan for an exact angle)."""
    return {"theta": 2 * math.pi / counts_pitch if counts_pitch else math.nan,
            "psi": 2 * math.pi / counts_yaw if counts_yaw else math.nan}


def format_paired(rows: list[tuple[str, str, str, dict[str, PairedDifference]]]) -> str:
    """A Markdown table: per case and controller against the reference, each metric's mean
    difference [95 % interval], marked * when real (the interval a count or more from 0)."""
    labels = [label for label, _, _ in PAIRED_METRICS]
    lines = ["| scenario | controller | against | pairs | " + " | ".join(labels) + " |",
             "|" + "---|" * (4 + len(labels))]
    for case, controller, reference, diffs in rows:
        pairs = max(d.pairs for d in diffs.values())
        cells = []
        for label in labels:
            d = diffs[label]
            interval = f" [{d.low:+.2g}, {d.high:+.2g}]" if math.isfinite(d.low) else ""
            cells.append(f"{d.mean:+.2g}{interval}{' *' if d.real else ''}")
        lines.append(f"| {case} | {controller} | {reference} | {pairs} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
