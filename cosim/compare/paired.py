"""Paired comparisons: each controller against a reference one on the same runs (the same
noise seeds and plant draws, run k against run k), over every pairing of their tunings, and
whether the difference is one the Aero 2 could see, after Holm's correction over the table.

Each cell (case, metric, controller against the reference) is one
:class:`cosim.stats.inference.Effect`: one group of run-by-run differences (controller -
reference, over the noise seeds) per pairing of tunings. Two controllers with their own
tunings pair every tuning with every one (3 x 3 = 9 groups): the difference must hold
whichever optimiser seed tuned either. A controller on the reference's own FMU (its ablation,
``IPBSMC_no_passivity`` against ``IPBSMC``) has the same tunings and pairs tuning k with
tuning k (3 groups), so that only the change it makes differs.

The floors are one encoder count of the axis (2 pi / counts rad): a difference is *real*
(``above`` or ``below``) when every group's mean lies beyond +-1 count, by one-sided t tests
at the family-wise 5 % that Holm's method gives over all the cells of the table
(:func:`cosim.stats.inference.decide`); the interval shown is the envelope of the groups'
t intervals at the cell's Holm level. An exact angle (no encoder) has no count to clear: its
cells stay undecided. A case with one run (no noise) has exact groups: the interval is the
range of the pairings' differences.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cosim.scenarios.controllers import fmu_of
from cosim.stats.inference import ALPHA, Decision, Effect, decide, finite_pairs
from cosim.studies.worker import RunOutcome

PAIRED_METRICS = (
    # (label, flat metric, axis whose encoder count is its floor)
    ("steady |e| theta (rad)", "theta.steady_state_band", "theta"),
    ("steady |e| psi (rad)", "psi.steady_state_band", "psi"),
    ("RMSE theta (rad)", "theta.rmse", "theta"),
    ("RMSE psi (rad)", "psi.rmse", "psi"),
)
REAL = ("above", "below")
"""The outcomes that make a difference real (:data:`cosim.stats.inference.OUTCOMES`)."""


@dataclass(frozen=True)
class PairedCell:
    """One cell of the paired table: what is compared, and its effect."""

    scenario: str
    controller: str
    reference: str
    metric: str
    """The label of :data:`PAIRED_METRICS`."""
    count: float
    """rad: one encoder count of the axis, the floor (nan: exact angles)."""
    pairings: tuple[tuple[str, str], ...]
    """(controller's tuning, reference's tuning) of each group."""
    effect: Effect


def encoder_counts(counts_pitch: int, counts_yaw: int) -> dict[str, float]:
    """One count per axis, rad (nan for an exact angle)."""
    return {"theta": 2 * math.pi / counts_pitch if counts_pitch else math.nan,
            "psi": 2 * math.pi / counts_yaw if counts_yaw else math.nan}


def pairings(controller: str, reference: str, mine: Sequence[str],
             theirs: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs of tunings compared: tuning k with tuning k for a controller on the
    reference's FMU with the same tunings (an ablation), else every one with every one."""
    if fmu_of(controller) == fmu_of(reference) and list(mine) == list(theirs):
        return list(zip(mine, theirs))
    return [(a, b) for a in mine for b in theirs]


def metric_values(outcomes: list[RunOutcome], metric: str) -> np.ndarray:
    """One value per run, in run order; nan for a run that did not complete."""
    return np.array([o.metrics[metric] if o.status == "complete" else math.nan
                     for o in outcomes], dtype=float)


def paired_cells(scenario: str, runs: dict[str, dict[str, list[RunOutcome]]], reference: str,
                 counts: dict[str, float]) -> list[PairedCell]:
    """The cells of one case: every metric of every controller of ``runs`` (controller ->
    tuning label -> outcomes, run k at index k) against ``reference``."""
    cells = []
    for controller, tuned in runs.items():
        if controller == reference:
            continue
        pairs = tuple(pairings(controller, reference, list(tuned), list(runs[reference])))
        for label, metric, axis in PAIRED_METRICS:
            groups = tuple(finite_pairs(metric_values(tuned[a], metric),
                                        metric_values(runs[reference][b], metric))
                           for a, b in pairs)
            count = counts[axis]
            floor = count if math.isfinite(count) else math.inf  # nothing to clear: undecided
            cells.append(PairedCell(scenario, controller, reference, label, count, pairs,
                                    Effect(groups, -floor, floor)))
    return cells


def format_paired(cells: list[PairedCell], decisions: list[Decision]) -> str:
    """A Markdown table: per case and controller against the reference, each metric's mean
    difference [interval at its Holm level], the level and the verdict, * when real."""
    labels = [label for label, _, _ in PAIRED_METRICS]
    lines = ["| scenario | controller | against | pairings | pairs | " + " | ".join(labels) + " |",
             "|" + "---|" * (5 + len(labels))]
    rows: dict[tuple[str, str, str], dict[str, tuple[PairedCell, Decision]]] = {}
    for cell, decision in zip(cells, decisions):
        rows.setdefault((cell.scenario, cell.controller, cell.reference), {})[cell.metric] = (cell, decision)
    for (scenario, controller, reference), by_metric in rows.items():
        pairs = max(d.pairs for _, d in by_metric.values())
        groups = len(next(iter(by_metric.values()))[0].pairings)
        lines.append(f"| {scenario} | {controller} | {reference} | {groups} | {pairs} | "
                     + " | ".join(_paired_cell(*by_metric[label]) for label in labels) + " |")
    real = sum(d.outcome in REAL for d in decisions)
    lines += ["", f"controller - reference: the mean over the pairings of tunings of the mean "
                  f"difference over the runs; [interval]: the envelope of the pairings' t "
                  f"intervals at the cell's Holm level (%; with one run per tuning, no noise, "
                  f"the range of the pairings' exact differences); above / below: every pairing's "
                  f"difference beyond + / - one encoder count of the axis, Holm over the "
                  f"{len(cells)} cells at a family-wise {ALPHA:.0%}; * real. "
                  f"{real} of {len(cells)} cells are real."]
    return "\n".join(lines)


def _paired_cell(cell: PairedCell, decision: Decision) -> str:
    if not math.isfinite(decision.mean):
        return "n/a"
    text = f"{decision.mean:+.2g}"
    if decision.high > decision.low:
        text += f" [{decision.low:+.2g}, {decision.high:+.2g}] {100 * decision.confidence:.3g}%"
    verdict = f"{decision.outcome} *" if decision.outcome in REAL else decision.outcome
    return f"{text} {verdict}"


def paired_report(cells: list[PairedCell], decisions: list[Decision]) -> dict[str, Any]:
    """The numbers of the paired table, for compare_paired.json (nan as null)."""
    def number(value: float) -> float | None:
        return value if math.isfinite(value) else None

    entries = []
    for cell, decision in zip(cells, decisions):
        per_group = iter(decision.per_group)  # the groups with a finite pair, in order
        groups = []
        for pairing, group in zip(cell.pairings, cell.effect.groups):
            mean, low, high = next(per_group) if len(group) else (math.nan,) * 3
            groups.append({"tunings": list(pairing), "pairs": len(group), "mean": number(mean),
                           "low": number(low), "high": number(high)})
        entries.append({
            "scenario": cell.scenario, "controller": cell.controller, "against": cell.reference,
            "metric": cell.metric, "floor": number(cell.count), "outcome": decision.outcome,
            "real": decision.outcome in REAL, "mean": number(decision.mean),
            "low": number(decision.low), "high": number(decision.high),
            "confidence": decision.confidence, "p_adjusted": number(decision.p_adjusted),
            "pairs": decision.pairs, "groups": groups})
    return {"alpha": ALPHA, "family": len(cells), "difference": "controller - against",
            "cells": entries}


def write_paired(cells: list[PairedCell], out: Path) -> list[Decision]:
    """Judge ``cells`` as one family; write compare_paired.md and compare_paired.json."""
    decisions = decide([cell.effect for cell in cells])
    (out / "compare_paired.md").write_text(format_paired(cells, decisions) + "\n", encoding="utf-8")
    (out / "compare_paired.json").write_text(
        json.dumps(paired_report(cells, decisions), indent=2) + "\n", encoding="utf-8")
    return decisions
