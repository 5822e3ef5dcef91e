"""Study files: which scenario, which parameters to vary and how (a grid, Monte Carlo, or
both), read strictly and checked against the FMUs before any run starts.

A parameter is named ``Component.variable`` (a parameter of the system's plant or
controller component, as its model description spells it: ``IPBSMC.lambda_theta``,
``Aero2Plant.Jp``, the controller's model copy ``IPBSMC.Jp``) or ``disturbance.seed`` /
``disturbance.scale``. See ``cosim/studies/*.toml`` for examples.

Grid values: a list, ``{start, stop, num}`` (evenly spaced, both ends), ``{start, stop,
step}`` (from start, up to stop inclusive) or ``{factors = [...]}`` (the nominal value times
each factor; ``scales = [...]`` lists parameters that take the same factor). Monte Carlo draws, per run, from ``uniform``
(``relative = r``: nominal x U(1 - r, 1 + r); or ``low``/``high``) or ``normal``
(``relative = r``: nominal x N(1, r); or ``mean`` (default nominal) and ``std``). A relative
draw may list ``scales = ["Component.variable", ...]``: parameters that are parts of the
same physical quantity and take the same factor (the yaw inertia Jy and the part of it
that turns with pitch, Jy_pitch). With both, every grid point gets the same Monte Carlo
samples (common random numbers).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cosim.scenarios.controllers import CONTROLLERS, GAINS, VARIANTS
from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.tomlfile import Fields, read_toml, resolve_shipped, shown

from .margins import MarginCriteria, read_criteria

STUDY_DIR = Path(__file__).parent
"""Shipped study and tune files (``python -m cosim study robustness_mc``)."""
MAX_RUNS = 1_000_000
"""Largest study accepted (a typo in a range should not plan a billion runs)."""
MAX_NORMAL_RELATIVE = 10.0
"""Largest ``relative`` of a normal draw: a factor N(1, 10) already flips the parameter's
sign in 46 % of the draws; beyond, the drawn values only overflow."""


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn in the Monte Carlo part.

    ``kind`` is ``uniform`` or ``normal``; with ``relative`` set the draw is the nominal
    value times (1 + u), u ~ U(-r, r) or N(0, r), and each parameter of ``scales`` gets its
    own nominal times the same factor; otherwise (low, high) or (mean, std) (a mean of None
    is the nominal value).
    """

    name: str
    kind: str
    relative: float | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    scales: tuple[str, ...] = ()

    def draw(self, rng: np.random.Generator, count: int,
             nominal: dict[str, float]) -> dict[str, np.ndarray]:
        """``count`` samples of this parameter and of those it scales, by name."""
        if self.relative is not None:
            u = (rng.uniform(-self.relative, self.relative, count) if self.kind == "uniform"
                 else rng.normal(0.0, self.relative, count))
            return {name: nominal[name] * (1.0 + u) for name in (self.name, *self.scales)}
        if self.kind == "uniform":
            return {self.name: rng.uniform(self.low, self.high, count)}
        mean = nominal[self.name] if self.mean is None else self.mean
        return {self.name: rng.normal(mean, self.std, count)}


@dataclass(frozen=True)
class Study:
    """A parsed study file.

    Attributes
    ----------
    grid : tuple of (name, values)
        Grid axes in file order.
    distributions : tuple of Distribution
        Monte Carlo parameters (empty: no Monte Carlo).
    count, seed : int
        Monte Carlo samples per grid point and the seed of their draws.
    plot_metrics : tuple of str
        Metrics the plots show (``theta.iae``, ...); every metric is in the table.
    """

    name: str
    description: str
    scenario: Scenario
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    distributions: tuple[Distribution, ...]
    count: int
    seed: int
    plot_metrics: tuple[str, ...]
    source: Path
    controller: str | None = None
    """A project controller FMU (PID, ...) or .fmu path that replaces the system's."""
    factor_axes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """The grid axes given as factors of the nominal value, each with the parameters that
    take the same factor."""
    controllers: tuple[str, ...] = ()
    """Controllers (:data:`cosim.scenarios.controllers.CONTROLLERS`, variants) that each run
    every run of the study, with ``gains``; empty: the system's (or ``controller``)."""
    gains: str = "tuned"
    margins: MarginCriteria | None = None
    """The bounds of a margin study (:mod:`cosim.studies.margins`)."""

    def with_count(self, count: int) -> "Study":
        """The same study with ``count`` Monte Carlo samples (same distributions and seed;
        the samples differ from the full study's first ones, each column being drawn in turn)."""
        return replace(self, count=count)

    @property
    def parameter_names(self) -> list[str]:
        """Every varied parameter: the grid's (each followed by those it scales), then the
        Monte Carlo ones."""
        return [n for name, _ in self.grid for n in (name, *self.factor_axes.get(name, ()))] \
            + self.drawn_names

    @property
    def drawn_names(self) -> list[str]:
        """The Monte Carlo parameters, each followed by those it scales."""
        return [n for d in self.distributions for n in (d.name, *d.scales)]

    @property
    def size(self) -> int:
        """Number of runs."""
        return math.prod(len(v) for _, v in self.grid) * (self.count if self.distributions else 1)

    def runs(self, nominal: dict[str, float]) -> list[dict[str, Any]]:
        """The parameter values of every run, in run-id order (grid-major)."""
        samples: list[dict[str, Any]] = [{}]
        if self.distributions:
            rng = np.random.default_rng(self.seed)
            columns = {name: values for d in self.distributions
                       for name, values in d.draw(rng, self.count, nominal).items()}
            samples = [{name: float(values[j]) for name, values in columns.items()}
                       for j in range(self.count)]
        names = [name for name, _ in self.grid]
        runs = []
        for point in itertools.product(*(values for _, values in self.axis_values(nominal))):
            values = dict(zip(names, point))
            for name, value in zip(names, point):
                for scaled in self.factor_axes.get(name, ()):  # the axis' factor, again
                    values[scaled] = nominal[scaled] * (value / nominal[name])
            for sample in samples:
                runs.append({**values, **sample})
        return runs

    def check_nominal(self, nominal: dict[str, float]) -> None:
        """A factor axis needs a nominal value that factors can scale (not 0)."""
        for name in self.factor_axes:
            if not (nominal[name] != 0 and math.isfinite(nominal[name])):
                raise ConfigError(f"{self.source}: field 'grid.{name}.factors': its nominal value "
                                  f"is {nominal[name]!r}, which factors cannot scale: give values")

    def axis_values(self, nominal: dict[str, float]) -> list[tuple[str, tuple[Any, ...]]]:
        """The grid axes with the values the runs take (factor axes times their nominal)."""
        return [(name, tuple(nominal[name] * f for f in values) if name in self.factor_axes
                 else values) for name, values in self.grid]


def _grid_values(f: Fields, key: str) -> tuple[tuple[Any, ...], tuple[str, ...] | None]:
    """An axis' values, and for a ``factors`` axis the parameters it scales (else None)."""
    raw = f.data[key]

    def where(suffix: str = "") -> str:
        return f"{f.source}: field 'grid.{key}{suffix}'"

    if isinstance(raw, dict) and "factors" in raw:
        sub = f.table(key)
        factors, scales = sub.get("factors", list), sub.get("scales", list, [])
        sub.done()
        if not factors or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                  and math.isfinite(v) and v >= 0 for v in factors):
            raise ConfigError(f"{where('.factors')}: must list finite numbers >= 0, got {factors!r}")
        if any(not isinstance(name, str) for name in scales):
            raise ConfigError(f"{where('.scales')}: must list parameter names (strings), got {scales!r}")
        return tuple(float(v) for v in factors), tuple(scales)

    if isinstance(raw, list):
        values = tuple(raw)
        if not values:
            raise ConfigError(f"{where()}: empty list of values")
        if not all(isinstance(v, bool | int | float) for v in values):
            raise ConfigError(f"{where()}: values must be numbers or booleans, got {raw!r}")
        f.get(key, list)
        return values, None
    sub = f.table(key)
    start, stop = sub.get("start", float), sub.get("stop", float)
    num, step = sub.get("num", int, None), sub.get("step", float, None)
    sub.done()
    if (num is None) == (step is None):
        raise ConfigError(f"{where()}: give exactly one of 'num' or 'step'")
    for name, value in (("start", start), ("stop", stop), ("step", step)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{where('.' + name)}: must be finite, got {value}")
    if num is not None:
        if not 1 <= num <= MAX_RUNS:
            raise ConfigError(f"{where('.num')}: must be from 1 to {MAX_RUNS:,}, got {shown(num)}")
        values = np.linspace(start, stop, num) if num > 1 else np.array([start])
    else:
        if not step > 0:
            raise ConfigError(f"{where('.step')}: must be > 0, got {step}")
        if stop < start:
            raise ConfigError(f"{where()}: empty range, stop {stop} < start {start}")
        count = math.floor((stop - start) / step + 1e-9) + 1  # counted before allocating
        if not count <= MAX_RUNS:
            raise ConfigError(f"{where()}: {count:.3g} values, more than the {MAX_RUNS:,} runs a "
                              f"study may have: use a larger step")
        values = start + step * np.arange(count)
    integral = all(isinstance(sub.data[k], int) for k in ("start", "stop") if k in sub.data) and \
        (step is None or float(step).is_integer())
    return tuple(int(round(v)) if integral and num is None else float(v) for v in values), None


def _distribution(f: Fields, key: str) -> Distribution:
    sub = f.table(key)

    def where(suffix: str = "") -> str:
        return f"{f.source}: field 'monte_carlo.parameters.{key}{suffix}'"

    kind = sub.get("distribution", str)
    if kind not in ("uniform", "normal"):
        raise ConfigError(f"{where('.distribution')}: 'uniform' or 'normal', got {kind!r}")
    relative = sub.get("relative", float, None)
    if kind == "uniform":
        low, high = sub.get("low", float, None), sub.get("high", float, None)
        mean = std = None
    else:
        mean, std = sub.get("mean", float, None), sub.get("std", float, None)
        low = high = None
    scales = sub.get("scales", list, [])
    sub.done()
    if any(not isinstance(name, str) for name in scales):
        raise ConfigError(f"{where('.scales')}: must list parameter names (strings), got {scales!r}")
    if scales and relative is None:
        raise ConfigError(f"{where('.scales')}: needs a 'relative' draw (the factor they share)")
    for name, value in (("low", low), ("high", high), ("mean", mean), ("std", std)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{where('.' + name)}: must be finite, got {value}")
    if relative is not None:
        if not (relative >= 0 and math.isfinite(relative)):
            raise ConfigError(f"{where('.relative')}: must be >= 0, got {relative}")
        if kind == "uniform" and relative > 1:  # 1e308 was an OverflowError in the draw
            raise ConfigError(f"{where('.relative')}: at most 1 (the factor 1 +- relative "
                              f"must not change the parameter's sign), got {relative}")
        if kind == "normal" and relative > MAX_NORMAL_RELATIVE:
            raise ConfigError(f"{where('.relative')}: at most {MAX_NORMAL_RELATIVE:g}, "
                              f"got {relative}")
        if any(v is not None for v in (low, high, mean, std)):
            raise ConfigError(f"{where()}: 'relative' excludes low/high/mean/std")
    elif kind == "uniform" and (low is None or high is None or not high >= low):
        raise ConfigError(f"{where()}: uniform needs 'relative', or 'low' <= 'high'")
    elif kind == "uniform" and not math.isfinite(high - low):
        raise ConfigError(f"{where()}: 'high' - 'low' must be a finite number, got "
                          f"{high} - {low}")
    elif kind == "normal" and (std is None or not std >= 0):
        raise ConfigError(f"{where()}: normal needs 'relative', or 'std' >= 0")
    return Distribution(key, kind, relative, low, high, mean, std, tuple(scales))


TUNE_PREFIX = "tune_"
"""Shipped tune files are named tune_<controller>; the other shipped files are studies."""


def shipped_names(kind: str) -> list[str]:
    """The shipped ``study`` or ``tune`` file names."""
    names = sorted(p.stem for p in STUDY_DIR.glob("*.toml"))
    return [n for n in names if n.startswith(TUNE_PREFIX) == (kind == "tune")]


def resolve_study_path(name_or_path: str | Path, kind: str = "study") -> Path:
    """A path, or the file of a shipped ``kind`` (``study`` or ``tune``) name."""
    return resolve_shipped(name_or_path, STUDY_DIR, f"{kind} file", shipped_names(kind))


def scenario_field(f: Fields, path: Path) -> Scenario:
    """The scenario of a study or tune file: ``scenario`` (a shipped name or a .toml
    relative to the file), run by ``controller`` if given, cut to ``duration`` if given."""
    ref = f.get("scenario", str)
    candidate = Path(ref)
    if candidate.suffix == ".toml" and not candidate.is_absolute():
        candidate = path.parent / candidate
    scenario = load_scenario(candidate if candidate.suffix == ".toml" else ref)
    controller = f.get("controller", str, None)
    if controller:
        scenario = scenario.for_controller(controller)
    duration = f.get("duration", float, None)
    if duration is not None:
        if not 0 < duration < math.inf:
            raise ConfigError(f"{path}: field 'duration' must be finite and > 0, got {duration}")
        scenario = scenario.with_changes(duration=duration)
        scenario.check_size(f"{path}: field 'duration' on the scenario {scenario.source}")
    return scenario


def load_study(path: Path | str) -> Study:
    """Read a study file (structure and values; names are checked by the study plan)."""
    path = resolve_study_path(path)
    f = Fields(read_toml(path), path)
    scenario = scenario_field(f, path)
    controller = f.get("controller", str, None)
    grid_fields = f.table("grid")
    axes = {key: _grid_values(grid_fields, key) for key in list(grid_fields.data)}
    grid_fields.done()
    grid = tuple((key, values) for key, (values, _) in axes.items())
    factor_axes = {key: scales for key, (_, scales) in axes.items() if scales is not None}
    mc = f.table("monte_carlo")
    distributions: tuple[Distribution, ...] = ()
    count = seed = 0
    if mc.data:
        count = mc.get("count", int)
        seed = mc.seed("seed", 0)
        params = mc.table("parameters", required=True)
        distributions = tuple(_distribution(params, key) for key in params.data)
        params.done()
        mc.done()
        if not 1 <= count <= MAX_RUNS:
            raise ConfigError(f"{path}: field 'monte_carlo.count' must be from 1 to "
                              f"{MAX_RUNS:,}, got {shown(count)}")
        if not distributions:
            raise ConfigError(f"{path}: field 'monte_carlo.parameters' is empty")
    study = Study(name=f.name("name", path.stem), description=f.get("description", str, ""),
                  scenario=scenario, grid=grid, distributions=distributions, count=count,
                  seed=seed, plot_metrics=tuple(f.get("plot_metrics", list, ["theta.iae", "psi.iae"])),
                  source=path, controller=controller, factor_axes=factor_axes,
                  controllers=_controllers(f, path), gains=f.get("gains", str, "tuned"),
                  margins=read_criteria(f))
    f.done()
    _check_combination(study, path)
    if not study.parameter_names:
        raise ConfigError(f"{path}: nothing to vary: give a [grid] or a [monte_carlo] table")
    duplicates = {n for n in study.parameter_names if study.parameter_names.count(n) > 1}
    for axis, scales in factor_axes.items():
        for name in scales:
            if name in duplicates or name == axis:
                raise ConfigError(f"{path}: field 'grid.{axis}.scales' names {name!r}, which "
                                  f"is varied by itself as well")
    if duplicates:
        raise ConfigError(f"{path}: parameter {sorted(duplicates)[0]!r} is both in the grid "
                          f"and in the Monte Carlo part")
    if study.size > MAX_RUNS:
        raise ConfigError(f"{path}: {study.size} runs exceed the limit of {MAX_RUNS}")
    return study


def _controllers(f: Fields, path: Path) -> tuple[str, ...]:
    names = f.get("controllers", list, [])
    known = (*CONTROLLERS, *VARIANTS)
    for name in names:
        if name not in known:
            raise ConfigError(f"{path}: field 'controllers': unknown controller {name!r} "
                              f"(use {', '.join(known)})")
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: field 'controllers' lists a controller twice")
    return tuple(names)


def _check_combination(study: Study, path: Path) -> None:
    if study.gains not in GAINS:
        raise ConfigError(f"{path}: field 'gains' must be one of {', '.join(GAINS)}, "
                          f"got {study.gains!r}")
    if study.controller and study.controllers:
        raise ConfigError(f"{path}: give 'controller' or 'controllers', not both")
    if study.margins is None:
        return
    if study.distributions:
        raise ConfigError(f"{path}: a margin study ([margins]) sweeps a grid: it takes no "
                          f"[monte_carlo] table")
    steady_from = study.scenario.metrics.steady_state_from
    if steady_from >= study.scenario.duration:
        raise ConfigError(f"{path}: field 'duration': a margin study judges the steady error from "
                          f"{steady_from:g} s (the scenario's steady_state_from), so it must run "
                          f"longer than that, got {study.scenario.duration:g} s")
    if not 1 <= len(study.grid) <= 2:
        raise ConfigError(f"{path}: a margin study sweeps one or two [grid] axes (a plot per "
                          f"parameter pair), got {len(study.grid)}")
