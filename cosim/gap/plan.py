"""From configurations of the terms to runs: each configuration (a value for some terms, the
twin's for the rest) is run on both cases, at each encoder phase, through the study
machinery (names checked against the FMUs, the noise calibrated once on the twin).

An encoder phase k of R moves both encoders' zeros by k/R of a count: a change no lab can see
(a zero is only known to within a count), which shifts where the counts fall and so makes the
spread that tells a term's contribution from none (:func:`cosim.gap.figures.contributions`).
Phase 0 is the plant as the terms say.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.master.system import load_system
from cosim.scenarios.controllers import controller_scenario
from cosim.studies.study import Prepared, prepare
from cosim.studies.worker import RunTask

from .paper import CASES, Target
from .terms import GapSpec, plant_values

CONTROLLER = "IPBSMC"
"""The paper's law, run with its shipped tuned gains: the gap is the project's twin's."""
OFFSETS = {"theta_enc_offset": "counts_pitch", "psi_enc_offset": "counts_yaw"}
"""The encoder zeros an encoder phase moves, and the counts that set its step."""


@dataclass(frozen=True)
class Config:
    """A configuration: ``point`` (term name -> its value) over the twin, run at ``phases``
    encoder phases on every case."""

    label: str
    point: dict[str, float]
    phases: int


class GapPlan:
    """The prepared cases and the runs of any configuration."""

    def __init__(self, spec: GapSpec, targets: tuple[Target, ...], system: Path,
                 fmu_dir: Path) -> None:
        self.spec, self.targets = spec, targets
        self.plant = load_system(system).plant
        self.parameters = tuple(dict.fromkeys([*spec.parameters, *OFFSETS]))
        self.names = [self.name(p) for p in self.parameters]
        self.cases: dict[str, Prepared] = {}
        for case, base in spec.scenarios.items():
            scenario, fmu = controller_scenario(base, CONTROLLER, "tuned")
            self.cases[case] = prepare(scenario, self.names, (), spec.source, system, fmu_dir,
                                       controller=fmu)
        self.twin = {case: prepared.scenario.plant_start_values()
                     for case, prepared in self.cases.items()}
        """Every plant parameter of the twin, per case."""

    def name(self, parameter: str) -> str:
        """The study name of a plant parameter (``Aero2Plant.K_sp``)."""
        return f"{self.plant}.{parameter}"

    @property
    def payload(self):
        """The FMUs and the system, the same for every case."""
        return self.cases[CASES[0]].payload

    def runs_per_config(self, phases: int) -> int:
        return len(CASES) * phases

    def values(self, case: str, config: Config, phase: int) -> dict[str, Any]:
        """Every varied parameter of one run, by study name."""
        twin = self.twin[case]
        values = {**twin, **plant_values(self.spec, config.point, twin)}
        for offset, counts in OFFSETS.items():
            count = int(values[counts])
            if count:
                values[offset] = values[offset] + phase / config.phases * 2 * math.pi / count
        return {self.name(p): values[p] for p in self.parameters}

    def tasks(self, config: Config, first_id: int) -> list[tuple[RunTask, str, int]]:
        """The runs of ``config`` from id ``first_id`` on: (task, case, phase), cases first."""
        out = []
        run_id = first_id
        for case in CASES:
            for phase in range(config.phases):
                out.append((self.cases[case].task(run_id, self.values(case, config, phase)),
                            case, phase))
                run_id += 1
        return out

    def fingerprint(self) -> str:
        """What a resumed study must share with the one on disk: the terms (their parameters
        and ranges), the budget, the scenarios, the targets (the optimiser's distance), the
        FMUs and the noise level; not the words that describe terms and targets."""
        terms = [(t.name, t.parameters, t.low, t.high, t.relative) for t in self.spec.terms]
        targets = [(t.case, t.figure, t.value, t.kind, t.weight) for t in self.targets]
        parts = (terms, self.spec.phases, self.spec.population,
                 self.spec.maxiter, self.spec.seed, targets,
                 [(case, repr(p.scenario), p.calm_rms) for case, p in self.cases.items()],
                 [b.digest for b in self.payload[1]])
        return hashlib.sha256(repr(parts).encode("utf-8")).hexdigest()
