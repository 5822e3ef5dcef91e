"""The study's power: which weakened controllers (:mod:`.weakenings`) each scenario tells
from the shipped one.

Two questions per weakening:

- does the **default study** (``python -m cosim``: the undisturbed and disturbed lab cases,
  noise seed 1) fail its own bounds (:mod:`cosim.report.checks`) with it, where the shipped
  controller meets them?
- does each scenario show it **in its figures**: is one of the figures it is judged on
  (steady error and RMSE, and the figures of the claims on that scenario) worse with the
  weakening than with the shipped controller by more than the figure's floor, run by run
  over the noise seeds, after Holm's correction over the whole table?

Both with the best tuning of IPBSMC (the shipped gains).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cosim.report.checks import DEFAULT_BOUNDS, failed_checks, margin_failures
from cosim.scenarios.scenario import load_scenario
from cosim.stats.inference import Decision, Effect, decide

from .figures import FIGURES, shown
from .plan import CLAIMED, ArmKey, Planner
from .run import RunRecord
from .spec import Claim
from .verdicts import values
from .weakenings import Change

BASE_FIGURES = ("steady_error", "rmse", "oscillation")
"""Figures every scenario of the power table is judged on, besides its claims'."""


@dataclass(frozen=True)
class PowerScenario:
    """A scenario of the power table, with the settings its claims run it with and the
    figures it is judged on."""

    name: str
    settings: dict[str, Any]
    figures: tuple[str, ...]


def power_scenarios(claims: list[Claim]) -> list[PowerScenario]:
    """The default study's cases, then every scenario a claim runs (in claim order)."""
    found: dict[str, PowerScenario] = {}
    for name in DEFAULT_BOUNDS:
        found[name] = PowerScenario(name, {}, BASE_FIGURES)
    for claim in claims:
        known = found.get(claim.scenario)
        figures = (known.figures if known else BASE_FIGURES)
        if claim.figure_name not in figures:
            figures = (*figures, claim.figure_name)
        found[claim.scenario] = PowerScenario(claim.scenario,
                                              known.settings if known else claim.settings,
                                              figures)
    return list(found.values())


def plan_power(planner: Planner, scenarios: list[PowerScenario],
               weakenings: dict[str, Change]) -> None:
    """Plan the shipped controller's and every weakening's arm on every scenario."""
    for s in scenarios:
        planner.arm(s.name, CLAIMED, None, s.settings)
        for change in weakenings.values():
            planner.arm(s.name, CLAIMED, change, s.settings)


@dataclass(frozen=True)
class PowerCell:
    """One weakening on one scenario."""

    weakening: str
    scenario: str
    detected: bool
    by: str
    """What showed it: the figure(s) or the failed bound(s); '' when nothing did."""
    decisions: dict[str, Decision]


def judge_power(planner: Planner, records: dict[int, RunRecord], scenarios: list[PowerScenario],
                weakenings: dict[str, Change]) -> tuple[list[PowerCell], dict[str, dict[str, Any]]]:
    """Every (weakening, scenario) cell by its figures, one Holm family; and the default
    study's bounds per weakening (``"shipped"`` included)."""
    cells, effects = [], []
    for s in scenarios:
        scenario = load_scenario(s.name)
        shipped = planner.arm(s.name, CLAIMED, None, s.settings)
        for name, change in weakenings.items():
            weak = planner.arm(s.name, CLAIMED, change, s.settings)
            for fig_name in s.figures:
                fig = FIGURES[fig_name]
                d = (values(records, planner, weak, fig, scenario)
                     - values(records, planner, shipped, fig, scenario))
                floor = fig.floor(scenario)
                effects.append(((name, s.name, fig_name), Effect((d[np.isfinite(d)],), floor, floor)))
    decisions = decide([e for _, e in effects])
    by_cell: dict[tuple[str, str], dict[str, Decision]] = {}
    for ((name, scenario, fig_name), _), decision in zip(effects, decisions):
        by_cell.setdefault((name, scenario), {})[fig_name] = decision
    for (name, scenario), found in by_cell.items():
        worse = [f for f, d in found.items() if d.outcome == "above"]
        cells.append(PowerCell(name, scenario, bool(worse), ", ".join(worse), found))
    return cells, default_study_bounds(planner, records, weakenings)


def default_study_bounds(planner: Planner, records: dict[int, RunRecord],
                         weakenings: dict[str, Change]) -> dict[str, dict[str, Any]]:
    """Per weakening (and ``shipped``), the bounds of the default study its seed-1 runs and
    its linearised undisturbed loop fail: ``{"failed": [...], "detected": bool}``; detected
    when it fails a bound the shipped controller meets."""
    from cosim.analysis.summary import analyse  # python-control: seconds to import

    def failures(change: Change | None) -> list[str]:
        failed = []
        for case, bounds in DEFAULT_BOUNDS.items():
            key: ArmKey = planner.arm(case, CLAIMED, change, {})
            first = planner.arms[key].tasks[0]
            record = records.get(first.run_id)
            if record is None or record.status != "complete":
                failed.append(f"{case}: the run failed")
            else:
                failed += [f"{case}: {text}" for text in failed_checks(bounds, record.metrics)]
            if case == "undisturbed":
                linear = analyse(first.scenario, CLAIMED)
                failed += margin_failures({a: m.delay_margin_s for a, m in linear.margins.items()},
                                          linear.growing)
        return failed

    shipped = failures(None)
    out = {"shipped": {"failed": shipped, "detected": False}}
    for name, change in weakenings.items():
        failed = failures(change)
        out[name] = {"failed": failed, "detected": bool(set(failed) - set(shipped))}
    return out


def cell_summary(cell: PowerCell) -> str:
    """A table cell: ``yes (figure +x unit)`` for the largest real worsening, else ``no``."""
    if not cell.detected:
        return "no"
    name = cell.by.split(", ")[0]
    fig, d = FIGURES[name], cell.decisions[name]
    return f"yes ({name} {shown(fig, d.mean):+.2g} {fig.unit})"
