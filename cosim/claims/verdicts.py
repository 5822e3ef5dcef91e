"""From runs to verdicts: each claim's benefit as an :class:`~cosim.stats.inference.Effect`
(one group per pairing of tunings, the run-by-run differences over the noise seeds), every
claim one family for Holm, and the verdict with its reason.

- ``supported``: the benefit exceeds the floor for every tuning (``above``);
- ``refuted``: it is below the floor for every tuning (``below``): no benefit the Aero 2's
  sensors (or the stated share) resolve, or a harm;
- ``not testable on the Aero 2``: neither, and the reason says why (the interval straddles
  the floor; how much the claim's term is excited, from :mod:`.excitation`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.stats.inference import Decision, Effect, decide

from .figures import Figure, shown, transform, untransform
from .plan import ArmKey, Planner
from .run import RunRecord
from .spec import Claim

VERDICTS = {"above": "supported", "below": "refuted", "undecided": "not testable on the Aero 2"}


@dataclass(frozen=True)
class Verdict:
    """One claim judged: what claims.json holds for it."""

    claim: Claim
    decision: Decision
    floor: float
    """In the figure's comparison unit (log for ratio figures)."""
    claimed_mean: float
    """The claimed arms' mean figure in its comparison unit (log for a ratio figure; with
    plant draws, the mean degradation); claims.json gives it in the figure's unit."""
    other_mean: float
    reason: str

    @property
    def verdict(self) -> str:
        return VERDICTS[self.decision.outcome]

    def as_json(self) -> dict[str, Any]:
        fig, d = self.claim.figure, self.decision
        return {"id": self.claim.id, "claim": self.claim.claim, "paper": self.claim.paper,
                "scenario": self.claim.scenario, "ablation": self.claim.against,
                "figure": fig.label, "effect": shown(fig, d.mean), "ci_low": shown(fig, d.low),
                "ci_high": shown(fig, d.high), "unit": fig.unit, "floor": shown(fig, self.floor),
                "confidence": d.confidence, "p_adjusted": d.p_adjusted,
                "verdict": self.verdict, "reason": self.reason, "pairs": d.pairs,
                "tunings_pairings": d.groups,
                "claimed_mean": untransform(fig, self.claimed_mean) if not self.claim.draws
                else self.claimed_mean,
                "other_mean": untransform(fig, self.other_mean) if not self.claim.draws
                else self.other_mean,
                "per_tuning": [{"effect": shown(fig, m), "ci_low": shown(fig, lo),
                                "ci_high": shown(fig, hi)} for m, lo, hi in d.per_group]}


def values(records: dict[int, RunRecord], planner: Planner, key: ArmKey, fig: Figure,
           scenario: Scenario) -> np.ndarray:
    """The figure (in its comparison unit) of each run of an arm, nan for a failed run."""
    out = []
    for task in planner.arms[key].tasks:
        record = records.get(task.run_id)
        ok = record is not None and record.status == "complete"
        out.append(transform(fig, fig.value(record.metrics, scenario)) if ok else math.nan)
    return np.array(out)


def claim_floor(claim: Claim, scenario: Scenario) -> float:
    """The claim's floor in its figure's comparison unit."""
    fig = claim.figure
    if claim.floor is None:
        return fig.floor(scenario)
    return math.log1p(claim.floor / 100.0) if fig.ratio else claim.floor


def claim_effect(claim: Claim, arms: dict[str, list[ArmKey]],
                 arm_values: Callable[[ArmKey], np.ndarray], scenario: Scenario
                 ) -> tuple[Effect, float, float]:
    """The claim's Effect from its arms by role (:meth:`Planner.claim_arms`) and each arm's
    figures (``arm_values``, comparison unit, run k at index k); and the claimed and other
    arms' mean figures."""
    def of(role: str) -> list[np.ndarray]:
        runs = [arm_values(key) for key in arms[role]]
        if claim.draws:  # the degradation from the scenario's own plant, run by run
            runs = [drawn - arm_values(calm) for drawn, calm in zip(runs, arms[role + "_nominal"])]
        return runs

    claimed = of("claimed")
    floor = claim_floor(claim, scenario)
    if claim.kind == "bound":
        groups = [claim.bound - c for c in claimed]
        other_mean = claim.bound
    else:
        other = of("other")
        if claim.kind == "ablation":  # tuning k of the ablation with tuning k of the law
            groups = [o - c for o, c in zip(other, claimed)]
        else:  # a rival's tunings are its own: every one with every one
            groups = [o - c for c in claimed for o in other]
        other_mean = _mean(other)
    finite = tuple(g[np.isfinite(g)] for g in groups)
    return Effect(finite, floor, floor), _mean(claimed), other_mean


def _mean(samples: list[np.ndarray]) -> float:
    values = np.concatenate(samples) if samples else np.array([])
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else math.nan


def judge(claims: list[Claim], planner: Planner, records: dict[int, RunRecord],
          excitation: dict[str, dict[str, Any]]) -> list[Verdict]:
    """Every claim's verdict, the claims one Holm family."""
    built = []
    for claim in claims:
        scenario = load_scenario(claim.scenario)
        built.append(claim_effect(claim, planner.claim_arms(claim),
                                  lambda key: values(records, planner, key, claim.figure, scenario),
                                  scenario))
    decisions = decide([effect for effect, _, _ in built])
    verdicts = []
    for claim, (effect, claimed, other), decision in zip(claims, built, decisions):
        reason = _reason(claim, decision, effect.floor_high, excitation.get(claim.id))
        verdicts.append(Verdict(claim, decision, effect.floor_high, claimed, other, reason))
    return verdicts


def _reason(claim: Claim, d: Decision, floor: float, excited: dict[str, Any] | None) -> str:
    fig = claim.figure
    f = f"{shown(fig, floor):.3g} {fig.unit}"
    interval = (f"[{shown(fig, d.low):+.3g}, {shown(fig, d.high):+.3g}] {fig.unit} at "
                f"{100 * d.confidence:.1f} %")
    tunings = f"{d.groups} pairing{'s' if d.groups != 1 else ''} of tunings"
    size = f"; {excited['summary']}" if excited else ""
    if d.outcome == "above":
        return f"the benefit exceeds the floor {f} for each of {tunings}: {interval}{size}"
    if d.outcome == "below":
        harm = " (the claimed design does worse)" if d.high < 0 else ""
        return (f"the benefit is below the floor {f} for each of {tunings}{harm}: "
                f"{interval}{size}")
    if not d.pairs:
        return "no complete pair of runs: the runs failed (runs.csv has their messages)"
    return (f"the interval {interval} straddles the floor {f}: {d.pairs} pairs over {tunings} "
            f"cannot tell a benefit beyond the floor from none{size}")
