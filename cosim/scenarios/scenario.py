"""Scenarios: what to simulate (parameter set, gains, references, disturbance, duration).

A scenario is a TOML file; ``undisturbed`` and ``disturbed`` ship in ``cosim/scenarios``.
Every key is checked: an unknown key or a wrong type is an error naming file and field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cosim.exceptions import ConfigError
from cosim.tomlfile import Fields, read_toml, resolve_shipped
from fmu_src.control import GAIN_NAMES, IPBSMCGains
from fmu_src.exceptions import ParameterError
from fmu_src.noise import RELATIVE_TO, BandLimitedWhiteNoise
from fmu_src.parameters import PlantParameters, load_parameter_set
from fmu_src.reference import Ramp, Reference, Sinusoid, Step
from fmu_src.simulation import ClosedLoopCase

from .limits import STEP_FIT, check_pitch_reach, gains_for, max_steps

SCENARIO_DIR = Path(__file__).parent
SIGNALS = ("theta_ref", "psi_ref", "theta_ref_dot", "psi_ref_dot", "theta_ref_ddot",
           "psi_ref_ddot", "dVp", "dVy")
"""Signals a scenario provides to the system (``scenario.<name>`` in connections)."""


@dataclass(frozen=True)
class Disturbance:
    """Band-limited white noise added to both motor inputs (dVp, dVy).

    With ``std`` unset, the standard deviation of each axis is ``scale`` times a statistic
    of that axis' voltage in the same scenario run undisturbed (the paper's "10% of the
    control signal"; ``relative_to`` says which, :func:`fmu_src.noise.scale_base`); that
    calibration run is made first.
    """

    enabled: bool = False
    scale: float = 0.10
    relative_to: str = "rms"
    calibrated_on: str | None = None
    """The controller whose undisturbed run set ``std``, when a command calibrated it."""
    sample_time: float = 0.01
    seed: int = 1
    std: tuple[float, float] | None = None


@dataclass(frozen=True)
class MetricWindows:
    """Settings of the metrics (see cosim/report/metrics.py)."""

    settling_band: float = 0.05
    steady_state_from: float = 10.0


@dataclass(frozen=True)
class Scenario:
    """One simulation case."""

    name: str
    description: str
    plant_set: str
    controller_set: str
    plant_values: dict[str, Any]
    controller_values: dict[str, Any]
    reference_theta: Sinusoid | Reference
    """Pitch reference: a :class:`Sinusoid` for the plain form of ``[reference.theta]``,
    else a :class:`Reference` (see :func:`_reference`)."""
    reference_psi: Sinusoid | Reference
    duration: float
    step: float
    algorithm: str
    disturbance: Disturbance
    metrics: MetricWindows = field(default_factory=MetricWindows)
    source: Path | None = None
    controller_for: str = "IPBSMC"
    """The controller (FMU model identifier) that the ``[controller]`` gains are for."""
    estimator_values: dict[str, Any] = field(default_factory=dict)
    """``[estimator]``: parameters of the system's estimator component (its method...)."""
    value_sources: dict[str, Path] = field(default_factory=dict, repr=False, compare=False)
    """``"table.key"`` -> the file that set that value, where it is not :attr:`source` (a
    gains file): errors about the value name that file."""

    def source_of(self, table: str, key: str) -> Path | None:
        """The file that set ``[table] key``."""
        return self.value_sources.get(f"{table}.{key}", self.source)

    @property
    def steps(self) -> int:
        """Number of communication steps."""
        return int(round(self.duration / self.step))

    def check_size(self, where: str | None = None) -> None:
        """Raise :class:`ConfigError` unless the run can be made: a finite positive step no
        longer than the finite duration that divides it into whole steps, at most
        :func:`max_steps` steps (a step is a row of results.csv, about 600 bytes, and costs
        its time), a noise hold no shorter than the step. Checked when a scenario is read and again before a run; ``where`` names what
        set the values when it was not the scenario file (``--step``, a study file)."""
        where = where or f"{self.source or self.name}"
        if not (0 < self.step < math.inf and 0 < self.duration < math.inf):
            raise ConfigError(f"{where}: fields 'duration' ({self.duration!r}) and 'step' "
                              f"({self.step!r}) must be finite and > 0")
        if self.step > self.duration:
            raise ConfigError(f"{where}: field 'step' ({self.step}) exceeds 'duration' "
                              f"({self.duration})")
        steps, limit = self.duration / self.step, max_steps()
        if steps > limit:
            raise ConfigError(f"{where}: {steps:.3g} steps ('duration' / 'step') exceed the "
                              f"limit of {limit:,} (set the environment variable "
                              f"COSIM_MAX_STEPS to raise it)")
        if abs(steps - round(steps)) > STEP_FIT * steps:
            raise ConfigError(f"{where}: 'step' ({self.step:g} s) does not divide 'duration' "
                              f"({self.duration:g} s) into whole steps ({steps:.6g}): the last "
                              f"step would end past the duration")
        check_pitch_reach(self, where)
        d = self.disturbance
        if d.enabled and d.sample_time < self.step:
            raise ConfigError(f"{where}: field 'disturbance.sample_time' ({d.sample_time}) is "
                              f"shorter than the step ({self.step}): the noise is held per step")

    def with_changes(self, **changes: Any) -> "Scenario":
        """A copy with fields replaced."""
        return replace(self, **changes)

    def for_controller(self, name: str) -> "Scenario":
        """The scenario run by controller ``name``: the ``[controller]`` gains are dropped if
        they are another controller's (the controller then starts from its own defaults; a
        gains file can set them)."""
        if name == self.controller_for:
            return self
        return replace(self, controller_values={}, controller_for=name)

    def plant_parameters(self) -> PlantParameters:
        """The plant's physical parameters (set plus overrides)."""
        return self._parameters(self.plant_set, self.plant_values, "plant")

    def controller_model(self) -> PlantParameters:
        """The controller's model of the plant (set plus overrides)."""
        return self._parameters(self.controller_set, self.controller_values, "controller")

    def _parameters(self, set_name: str, values: dict[str, Any], table: str) -> PlantParameters:
        params = load_parameter_set(self._resolve(set_name))
        physical = {k: v for k, v in values.items() if k in params.as_dict()}
        try:
            return params.with_values(**physical)
        except (ParameterError, TypeError) as exc:
            raise ConfigError(f"{self.source}: [{table}]: {exc}") from None

    def _resolve(self, set_name: str) -> str:
        if set_name.endswith(".toml") and self.source is not None and not Path(set_name).is_absolute():
            return str(self.source.parent / set_name)
        return set_name

    def plant_start_values(self) -> dict[str, Any]:
        """Every plant FMU parameter: the set's values, then the scenario's overrides."""
        return {**self.plant_parameters().as_dict(), **self.plant_values}

    def controller_start_values(self) -> dict[str, Any]:
        """Every controller FMU parameter the scenario decides."""
        return {**self.controller_model().as_dict(), **self.controller_values}

    def estimator_start_values(self) -> dict[str, Any]:
        """Every estimator FMU parameter the scenario decides: its model is the
        controller's parameter set (``controller_parameter_set``; both run on the
        controller's side), with the ``[estimator]`` table's model values over it, not the
        ``[controller]`` table's (those belong to one controller: every controller must meet
        the same estimator); its sample time the scenario's step; then the ``[estimator]``
        values."""
        model = self._parameters(self.controller_set, self.estimator_values, "estimator")
        return {**model.as_dict(), "sample_time": self.step, **self.estimator_values}

    def closed_loop_case(self, disturbance_std: tuple[float, float] | None = None) -> ClosedLoopCase:
        """The same run for :func:`fmu_src.simulation.simulate_closed_loop` (direct, no FMI)."""
        gains = IPBSMCGains(**{k: v for k, v in self.controller_values.items() if k in GAIN_NAMES})
        x0 = tuple(float(self.plant_values.get(n, 0.0))
                   for n in ("theta_0", "psi_0", "theta_dot_0", "psi_dot_0"))
        return ClosedLoopCase(plant=self.plant_parameters(), model=self.controller_model(),
                              gains=gains, reference_theta=self.reference_theta,
                              reference_psi=self.reference_psi, duration=self.duration,
                              step=self.step, x0=x0,
                              integral_init=self.controller_values.get("integral_init", "surface"),
                              disturbance=None if disturbance_std is None
                              else self.signals(disturbance_std)[:, 6:8])

    def signals(self, disturbance_std: tuple[float, float] | None) -> np.ndarray:
        """The signal matrix, one row per step, columns :data:`SIGNALS` (the whole run at
        once: for short runs and checks; the master asks :meth:`signal_rows` chunk by chunk)."""
        return self.signal_rows(disturbance_std)(0, self.steps)

    def signal_rows(self, disturbance_std: tuple[float, float] | None
                    ) -> Callable[[int, int], np.ndarray]:
        """``rows(begin, end)``: the signal rows of steps begin .. end-1, the same values
        as those rows of :meth:`signals` (one noise draw for the run, held in a table of
        one value per noise sample, not per step)."""
        noise = None
        if disturbance_std is not None:
            noise = BandLimitedWhiteNoise(disturbance_std, self.disturbance.sample_time,
                                          self.disturbance.seed, self.duration)

        def rows(begin: int, end: int) -> np.ndarray:
            times = np.arange(begin, end) * self.step
            out = np.zeros((len(times), len(SIGNALS)))
            # Columns theta_ref, psi_ref, theta_ref_dot, ...: pitch in the even ones, yaw in the odd.
            for first, reference in ((0, self.reference_theta), (1, self.reference_psi)):
                out[:, first:6:2] = np.array(reference.evaluate_many(times.tolist())).reshape(3, -1).T
            if noise is not None:
                out[:, 6:8] = noise.at_times(times)
            return out
        return rows


def shipped_scenarios() -> list[str]:
    """Names of the scenarios that ship with the project."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """The file of a shipped scenario name or a path."""
    return resolve_shipped(name_or_path, SCENARIO_DIR, "scenario")


MAX_REFERENCE_COMPONENTS = 100
"""Most sinusoids, steps and ramps together in one axis' reference (each costs a pass over
the run's times in :meth:`Scenario.signals`: about 20 ms per sinusoid per 1e5 steps)."""
_COMPOSITE_FIELDS = ("sinusoids", "steps", "ramps", "prefilter_omega")


def _field(f: Fields, key: str) -> str:
    return f"{f.where}.{key}" if f.where else key


def _finite(f: Fields, key: str, default: Any = ...) -> float:
    value = f.get(key, float, default)
    if not math.isfinite(value):
        raise ConfigError(f"{f.source}: field {_field(f, key)!r} must be finite, got {value!r}")
    return value


def _frequency(f: Fields, key: str, nyquist: float, default: Any = ...) -> float:
    value = _finite(f, key, default)
    if value < 0:
        raise ConfigError(f"{f.source}: field {_field(f, key)!r} must be >= 0")
    if value > nyquist:
        raise ConfigError(f"{f.source}: field {_field(f, key)!r} ({value!r} Hz) is above half "
                          f"the sample rate, 1/(2 step) = {nyquist!r} Hz")
    return value


def _items(f: Fields, key: str) -> list[Fields]:
    items = f.get(key, list, [])
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ConfigError(f"{f.source}: field '{_field(f, key)}[{i}]' must be a table "
                              f"({{...}}), got {item!r}")
    return [Fields(item, f.source, f"{_field(f, key)}[{i}]") for i, item in enumerate(items)]


def _reference(f: Fields, step: float) -> Sinusoid | Reference:
    """One axis' ``[reference.<axis>]``.

    The plain form, ``amplitude``, ``frequency`` (Hz), ``phase``, ``offset`` (all optional,
    0 by default), is one :class:`Sinusoid`, as it always was. With any of ``sinusoids =
    [{amplitude, frequency, phase}, ...]``, ``steps = [{time, size}, ...]``, ``ramps =
    [{time, slope}, ...]`` or ``prefilter_omega`` (rad/s, required with a step or a ramp)
    it is a :class:`Reference`: ``offset``, then the plain-form sinusoid if one of its
    fields is given, then the listed ones. Frequencies lie in [0, 1/(2 step)].
    """
    nyquist = 0.5 / step
    plain = Sinusoid(_finite(f, "amplitude", 0.0), _frequency(f, "frequency", nyquist, 0.0),
                     _finite(f, "phase", 0.0), _finite(f, "offset", 0.0))
    if not any(key in f.data for key in _COMPOSITE_FIELDS):
        f.done()
        return plain
    lists = {key: _items(f, key) for key in ("sinusoids", "steps", "ramps")}
    given = any(key in f.data for key in ("amplitude", "frequency", "phase"))
    count = given + sum(len(items) for items in lists.values())
    if count > MAX_REFERENCE_COMPONENTS:
        counts = ", ".join(f"{len(items)} {key}" for key, items in lists.items())
        raise ConfigError(f"{f.source}: field {f.where!r} has {count} components ({counts}"
                          f"{', 1 sinusoid in its own fields' if given else ''}): at most "
                          f"{MAX_REFERENCE_COMPONENTS}")
    omega = f.get("prefilter_omega", float, None)
    f.done()
    if omega is not None and not (math.isfinite(omega) and 0 < omega <= math.pi / step):
        raise ConfigError(f"{f.source}: field {_field(f, 'prefilter_omega')!r} must be > 0 and "
                          f"at most pi/step = {math.pi / step!r} rad/s (the sample rate's "
                          f"Nyquist angular frequency), got {omega!r}")
    if omega is None and (lists["steps"] or lists["ramps"]):
        kind = "steps" if lists["steps"] else "ramps"
        raise ConfigError(f"{f.source}: missing field {_field(f, 'prefilter_omega')!r}: the "
                          f"{kind} in {_field(f, kind)!r} go through a critically damped "
                          "second-order prefilter of this natural frequency (rad/s)")
    sinusoids = [Sinusoid(plain.amplitude, plain.frequency, plain.phase)] if given else []
    for item in lists["sinusoids"]:
        sinusoids.append(Sinusoid(_finite(item, "amplitude"),
                                  _frequency(item, "frequency", nyquist),
                                  _finite(item, "phase", 0.0)))
        item.done()
    steps, ramps = [], []
    for item in lists["steps"]:
        steps.append(Step(_finite(item, "time"), _finite(item, "size")))
        item.done()
    for item in lists["ramps"]:
        ramps.append(Ramp(_finite(item, "time"), _finite(item, "slope")))
        item.done()
    return Reference(plain.offset, tuple(sinusoids), tuple(steps), tuple(ramps), omega)


def _values(f: Fields) -> dict[str, Any]:
    values = {}
    for key, value in f.data.items():
        if isinstance(value, bool | int | float | str):
            values[key] = value
        else:
            raise ConfigError(f"{f.source}: field '{f.where}.{key}' must be a number, a "
                              f"boolean or a string, got {value!r}")
    return values


def apply_gains(scenario: Scenario, path: Path) -> Scenario:
    """``scenario`` with the ``[controller]`` and ``[plant]`` values of a gains file over its
    own (the file ``python -m cosim tune`` writes)."""
    f = Fields(read_toml(Path(path)), Path(path))
    controller, plant = _values(f.table("controller")), _values(f.table("plant"))
    f.done()
    sources = {f"{table}.{key}": Path(path) for table, values in
               (("controller", controller), ("plant", plant)) for key in values}
    return scenario.with_changes(controller_values={**scenario.controller_values, **controller},
                                 plant_values={**scenario.plant_values, **plant},
                                 value_sources={**scenario.value_sources, **sources})


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read a scenario file and check every field.

    Names in ``[plant]`` and ``[controller]`` are FMU parameter names; they are checked
    against the FMUs when the run starts.
    """
    path = resolve_scenario_path(name_or_path)
    f = Fields(read_toml(path), path)
    plant_set = f.get("parameter_set", str, "aero2")
    scenario = Scenario(
        name=f.name("name", path.stem),
        description=f.get("description", str, ""),
        plant_set=plant_set,
        controller_set=f.get("controller_parameter_set", str, plant_set),
        duration=f.positive("duration"),
        step=f.positive("step", 0.002),
        algorithm=f.get("algorithm", str, "gauss-seidel"),
        plant_values=_values(f.table("plant")),
        controller_values=_values(f.table("controller")),
        reference_theta=_reference(f.table("reference").table("theta"), f.positive("step", 0.002)),
        reference_psi=_reference(f.table("reference").table("psi"), f.positive("step", 0.002)),
        disturbance=_disturbance(f.table("disturbance")),
        metrics=_metric_windows(f.table("metrics")),
        source=path,
        controller_for=gains_for(f),
        estimator_values=_values(f.table("estimator")),
    )
    reference = f.table("reference")
    for axis in reference.data:
        if axis not in ("theta", "psi"):
            raise ConfigError(f"{path}: unknown field 'reference.{axis}'")
    f.done()
    if scenario.algorithm not in ("gauss-seidel", "jacobi"):
        raise ConfigError(f"{path}: field 'algorithm' must be 'gauss-seidel' or 'jacobi', "
                          f"got {scenario.algorithm!r}")
    scenario.check_size()
    try:
        scenario.plant_parameters()
        scenario.controller_model()
    except ParameterError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return scenario


def _disturbance(f: Fields) -> Disturbance:
    std = f.get("std", list, None)
    if std is not None and (len(std) != 2 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and 0 <= v <= 1e300
            for v in std)):  # <= 1e300: finite, and an integer that a float holds
        raise ConfigError(f"{f.source}: field 'disturbance.std' must be two numbers >= 0 "
                          f"(V, front and rear motor), got {std!r}")
    result = Disturbance(
        enabled=f.get("enabled", bool, False),
        scale=f.get("scale", float, 0.10),
        relative_to=f.get("relative_to", str, "rms"),
        sample_time=f.positive("sample_time", 0.01),
        seed=f.seed("seed", 1),
        std=tuple(float(v) for v in std) if std is not None else None,
    )
    f.done()
    if not (math.isfinite(result.scale) and result.scale >= 0):
        raise ConfigError(f"{f.source}: field 'disturbance.scale' must be >= 0")
    if result.relative_to not in RELATIVE_TO:
        raise ConfigError(f"{f.source}: field 'disturbance.relative_to' must be "
                          f"{' or '.join(map(repr, RELATIVE_TO))}, got {result.relative_to!r}")
    return result


def _metric_windows(f: Fields) -> MetricWindows:
    result = MetricWindows(f.positive("settling_band", 0.05), f.get("steady_state_from", float, 10.0))
    f.done()
    if not 0 <= result.steady_state_from < math.inf:
        raise ConfigError(f"{f.source}: field 'metrics.steady_state_from' must be finite and "
                          f">= 0, got {result.steady_state_from!r}")
    return result
