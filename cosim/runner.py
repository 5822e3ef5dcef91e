"""Run one scenario as a co-simulation of FMUs: the glue between scenario, system, slaves,
algorithm and observers. Nothing computed is lost: a run that fails mid-way returns (and
the caller writes) every step recorded up to the fault, marked incomplete."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .algorithms import ALGORITHMS
from .build import DEFAULT_FMU_DIR, FMUS, build_fmu
from .exceptions import ConfigError, FMUError
from .metrics import rms
from .observers import Progress, Recorder
from .scenario import SIGNALS, Scenario
from .slave import FMUSlave, Slave
from .system import DEFAULT_SYSTEM, System, SystemSpec, load_system


@dataclass
class RunResult:
    """What a run produced. ``complete`` is false when it stopped at ``error``."""

    scenario: Scenario
    columns: dict[str, np.ndarray]
    units: dict[str, str | None]
    complete: bool
    error: str | None = None
    wall_time: float = 0.0
    disturbance_std: tuple[float, float] | None = None
    v_max: float = math.inf
    notes: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        """``complete``, or ``incomplete: <why>``."""
        return "complete" if self.complete else f"incomplete: {self.error}"


def resolve_fmu(reference: str, fmu_dir: Path) -> Path:
    """Path of a component's FMU: a project FMU name (built on demand) or a file path."""
    if reference in FMUS:
        path = fmu_dir / f"{reference}.fmu"
        if not path.is_file():
            build_fmu(reference, fmu_dir)
        return path
    path = Path(reference)
    if path.suffix != ".fmu":
        raise ConfigError(f"FMU {reference!r}: not a project FMU ({', '.join(FMUS)}) nor a .fmu path")
    return path


def _apply_values(slave: Slave, defaults: dict[str, Any], overrides: dict[str, Any],
                  scenario: Scenario, table: str) -> None:
    for name in overrides:
        var = slave.variables.get(name)
        if var is None or var.causality not in ("parameter", "input"):
            raise ConfigError(f"{scenario.source}: field '{table}.{name}': {slave.name} has no "
                              f"parameter {name!r}")
    values = {k: v for k, v in defaults.items() if k in slave.variables}
    values.update(overrides)
    slave.set_start_values(values)


def disturbance_std(scenario: Scenario, spec: SystemSpec, fmu_dir: Path) -> tuple[float, float] | None:
    """Standard deviation (V) of the noise on (dVp, dVy): stated, or scale x undisturbed RMS."""
    d = scenario.disturbance
    if not d.enabled:
        return None
    if d.std is not None:
        return d.std
    calm = scenario.with_changes(disturbance=type(d)(enabled=False))
    base = run_scenario(calm, spec, fmu_dir, progress=False)
    if not base.complete:
        raise FMUError(f"calibration run for the disturbance failed: {base.error}")
    return d.scale * rms(base.columns["Vp"]), d.scale * rms(base.columns["Vy"])


def run_scenario(scenario: Scenario, spec: SystemSpec | None = None,
                 fmu_dir: Path | str = DEFAULT_FMU_DIR, progress: bool = True,
                 algorithm: str | None = None) -> RunResult:
    """Co-simulate ``scenario`` on the system ``spec`` (default: the paper's closed loop).

    Raises
    ------
    ConfigError
        For a bad system, scenario field or connection (before any step runs).
    FMUError
        If an FMU cannot be loaded or initialised. A failure *during* the run does not
        raise: the result comes back with ``complete = False`` and the error.
    """
    spec = spec or load_system(DEFAULT_SYSTEM)
    fmu_dir = Path(fmu_dir)
    algorithm_name = algorithm or scenario.algorithm
    if algorithm_name not in ALGORITHMS:
        raise ConfigError(f"algorithm {algorithm_name!r}: choose from {', '.join(ALGORITHMS)}")
    std = disturbance_std(scenario, spec, fmu_dir)
    signals = scenario.signals(std).tolist()
    paths = {name: resolve_fmu(ref, fmu_dir) for name, ref in spec.components.items()}
    slaves: dict[str, Slave] = {}
    bar = None
    try:
        for name, path in paths.items():
            slaves[name] = FMUSlave(path, name)
        system = System(spec, slaves, list(SIGNALS))
        _apply_values(slaves[spec.plant], scenario.plant_start_values(),
                      scenario.plant_values, scenario, "plant")
        _apply_values(slaves[spec.controller], scenario.controller_start_values(),
                      scenario.controller_values, scenario, "controller")
        for slave in slaves.values():
            slave.initialize(0.0, scenario.duration)
        recorder = Recorder(system, scenario.steps, 0.0, scenario.step)
        bar = Progress(scenario.steps, scenario.name, enabled=progress)

        def observe(k: int, t: float) -> None:
            recorder(k, t)
            bar(k, t)

        start = time.perf_counter()
        error = None
        try:
            ALGORITHMS[algorithm_name]().run(system, 0.0, scenario.step, scenario.steps,
                                             signals, observe)
        except FMUError as exc:
            error = str(exc)
        except KeyboardInterrupt:
            error = f"interrupted by the user at t = {recorder.steps_done * scenario.step:.6g} s"
        wall = time.perf_counter() - start
        return RunResult(scenario, recorder.result(), {"time": "s", **recorder.units},
                         complete=error is None, error=error, wall_time=wall,
                         disturbance_std=std, v_max=scenario.plant_parameters().V_max)
    finally:
        if bar is not None:
            bar.close()
        for slave in slaves.values():
            slave.terminate()
        for slave in slaves.values():
            slave.free()
