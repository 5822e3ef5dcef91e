"""Every run the claims study makes, planned before the first one: the arms (a scenario run
by one controller, with one tuning, and perhaps a change), each over the same noise seeds
1..N (and plant draws) as every other arm of its scenario.

An arm is named by an :class:`ArmKey`; two claims that need the same arm share its runs. Run
ids are the plan's order (claims first, then the power's arms): the same options give the
same ids, which is what ``--resume`` relies on (with the plan's fingerprint).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cosim.master.system import load_system
from cosim.scenarios.controllers import controller_scenario, tunings
from cosim.scenarios.scenario import load_scenario
from cosim.studies.file import load_study
from cosim.studies.study import Prepared, calibrate_noise, prepare
from cosim.studies.worker import RunTask

from .spec import Claim
from .weakenings import Change

CLAIMED = "IPBSMC"
"""The paper's controller: every claim is about it."""


@dataclass(frozen=True)
class ArmKey:
    """What an arm runs."""

    scenario: str
    controller: str
    change: str = ""
    """The change's name ('' for the controller as tuned)."""
    settings: tuple[tuple[str, Any], ...] = ()
    draws: str = ""
    """The study whose plants the arm runs on ('' for the scenario's plant)."""
    tuning: int | None = None
    """The optimiser seed of the tuning (None: the best tuning)."""

    @property
    def label(self) -> str:
        """One line naming the arm, for runs.csv."""
        parts = [self.scenario, self.controller + (f"+{self.change}" if self.change else "")]
        parts += [",".join(f"{k}={v}" for k, v in self.settings)] if self.settings else []
        parts += [f"plants of {self.draws}"] if self.draws else []
        parts.append("best" if self.tuning is None else f"seed{self.tuning}")
        return " | ".join(parts)


@dataclass
class Arm:
    """An arm's runs: run k at index k (noise seed k + 1, plant draw k)."""

    key: ArmKey
    prepared: Prepared
    fmu: str
    tasks: list[RunTask] = field(default_factory=list)


@dataclass
class Plan:
    """Every arm, their runs and what the runs need."""

    arms: dict[ArmKey, Arm]
    seeds: int
    tunings: int

    def tasks(self) -> list[RunTask]:
        return [t for arm in self.arms.values() for t in arm.tasks]

    def fingerprint(self) -> str:
        """What a resumed study must share with the one on disk: every arm, its runs' values
        and ids, its scenario and the FMUs (by content)."""
        parts = [(key.label, [(t.run_id, sorted(t.values.items())) for t in arm.tasks],
                  repr(arm.prepared.scenario), [b.digest for b in arm.prepared.payload[1]])
                 for key, arm in self.arms.items()]
        return hashlib.sha256(repr(parts).encode("utf-8")).hexdigest()


class Planner:
    """Builds the arms, one engine's worth of preparation per arm, one calibration of the
    noise per scenario (on IPBSMC with its best tuning, so every arm meets the same noise)."""

    def __init__(self, seeds: int, tuning_count: int, system: Path, fmu_dir: Path) -> None:
        self.seeds, self.tuning_count = seeds, tuning_count
        self.system, self.fmu_dir = system, fmu_dir
        self.arms: dict[ArmKey, Arm] = {}
        self._noise: dict[str, tuple[float, float] | None] = {}
        self._next_id = 0

    def tunings(self, controller: str) -> tuple[int | None, ...]:
        """The tunings a claim's arms run: the first ``tuning_count`` optimiser seeds (one:
        the best alone)."""
        return (None,) if self.tuning_count == 1 else tunings(controller, "tuned")[:self.tuning_count]

    def arm(self, scenario_name: str, controller: str, change: Change | None = None,
            settings: dict[str, Any] | None = None, draws: str = "",
            tuning: int | None = None) -> ArmKey:
        """The key of the arm (planned on first use)."""
        key = ArmKey(scenario_name, controller, change.name if change else "",
                     tuple(sorted((settings or {}).items())), draws, tuning)
        if key not in self.arms:
            self.arms[key] = self._plan(key, change, settings or {})
        return key

    def _plan(self, key: ArmKey, change: Change | None, settings: dict[str, Any]) -> Arm:
        base = load_scenario(key.scenario)
        scenario, fmu = controller_scenario(base, key.controller, "tuned", key.tuning)
        if settings:
            scenario = scenario.with_changes(controller_values={**scenario.controller_values,
                                                                **settings})
        if change is not None:
            scenario = change.apply(scenario)
        noisy = scenario.disturbance.enabled
        drawn = load_study(key.draws).drawn_names if key.draws else []
        names = drawn + (["disturbance.seed"] if noisy else [])
        prepared = prepare(scenario, names, (), Path(f"claims {key.label}"), self.system,
                           self.fmu_dir, controller=fmu, calibrate=False)
        prepared = replace(prepared, calm_rms=self._calm(key.scenario))
        values = [{"disturbance.seed": k} for k in range(1, self.seeds + 1)] if noisy else [{}]
        if key.draws:
            plants = load_study(key.draws).with_count(len(values)).runs(prepared.nominal)
            values = [{**plant, **seed} for plant, seed in zip(plants, values)]
        arm = Arm(key, prepared, fmu)
        for run in values:
            arm.tasks.append(prepared.task(self._next_id, run))
            self._next_id += 1
        return arm

    def _calm(self, scenario_name: str) -> tuple[float, float] | None:
        if scenario_name not in self._noise:
            tuned, _ = controller_scenario(load_scenario(scenario_name), CLAIMED, "tuned")
            self._noise[scenario_name] = calibrate_noise(tuned, load_system(self.system),
                                                         self.fmu_dir)
        return self._noise[scenario_name]

    def claim_arms(self, claim: Claim) -> dict[str, list[ArmKey]]:
        """The arms of a claim by role: ``claimed`` and ``other`` (the ablation's or the
        rival's), one per tuning; with plant draws also ``claimed_nominal`` and
        ``other_nominal``, the same arms on the scenario's own plant."""
        arms: dict[str, list[ArmKey]] = {}
        draws = (claim.draws or "",) + (("",) if claim.draws else ())
        for plants in draws:
            suffix = "" if plants or not claim.draws else "_nominal"
            arms["claimed" + suffix] = [self.arm(claim.scenario, CLAIMED, None, claim.settings,
                                                 plants, t) for t in self.tunings(CLAIMED)]
            if claim.kind == "ablation":
                arms["other" + suffix] = [self.arm(claim.scenario, CLAIMED, claim.ablation,
                                                   claim.settings, plants, t)
                                          for t in self.tunings(CLAIMED)]
            elif claim.kind == "rival":
                arms["other" + suffix] = [self.arm(claim.scenario, claim.rival, None, {}, plants, t)
                                          for t in self.tunings(claim.rival)]
        return arms

    def plan(self) -> Plan:
        return Plan(self.arms, self.seeds, self.tuning_count)
