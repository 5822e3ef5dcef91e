"""The gap study's terms file (``terms.toml`` beside this module, or a user's of the same
form): the scenarios, the encoder phases, the optimiser's budget, and each non-ideality
with its plausible range. Every field is checked when the file is read: an unknown
parameter, a range outside the parameter's valid values or one that is empty is one line
naming the file and the field."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.tomlfile import Fields, read_toml
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import INTEGER_PARAMETERS, PARAMETER_NAMES, PARAMETER_RULES

TERMS_FILE = Path(__file__).parent / "terms.toml"
FRICTION_PAIRS = (("Fs_pitch", "Fc_pitch"), ("Fs_yaw", "Fc_yaw"))
"""(static, Coulomb) per axis: a static level below the Coulomb one is no valid plant."""


@dataclass(frozen=True)
class Term:
    """A non-ideality: ``parameters`` set together to ``x`` (``relative``: ``x`` times each
    one's value in the twin) for ``x`` in [low, high]."""

    name: str
    parameters: tuple[str, ...]
    low: float
    high: float
    relative: bool
    source: str

    def values(self, x: float, twin: dict[str, Any]) -> dict[str, float]:
        """The plant values of this term at ``x`` (integers rounded)."""
        out = {}
        for p in self.parameters:
            value = x * twin[p] if self.relative else x
            out[p] = int(round(value)) if p in INTEGER_PARAMETERS else value
        return out

    def describe(self, x: float) -> str:
        """``x`` as a table shows it (``x3.41``, ``0.21``)."""
        return f"x{x:.3g}" if self.relative else f"{x:.4g}"


@dataclass(frozen=True)
class GapSpec:
    """A parsed terms file."""

    terms: tuple[Term, ...]
    undisturbed: Scenario
    disturbed: Scenario
    phases: int
    population: int
    maxiter: int
    seed: int
    source: Path

    @property
    def scenarios(self) -> dict[str, Scenario]:
        return {"undisturbed": self.undisturbed, "disturbed": self.disturbed}

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every plant parameter a term sets, in the file's order."""
        return tuple(dict.fromkeys(p for t in self.terms for p in t.parameters))


def load_terms(path: Path | str = TERMS_FILE) -> GapSpec:
    """Read a terms file strictly; its scenarios too (relative to the file)."""
    path = Path(path)
    f = Fields(read_toml(path), path)
    study = f.table("study", required=True)
    scenarios = {case: _scenario(study, case, path) for case in ("undisturbed", "disturbed")}
    duration = study.get("duration", float, None)
    phases = study.get("phases", int, 1)
    study.done()
    if duration is not None:
        if not 0 < duration < math.inf:
            raise ConfigError(f"{path}: field 'study.duration' must be finite and > 0, got {duration!r}")
        scenarios = {case: s.with_changes(duration=duration) for case, s in scenarios.items()}
        for s in scenarios.values():
            s.check_size(f"{path}: field 'study.duration'")
    if not 1 <= phases <= 10:
        raise ConfigError(f"{path}: field 'study.phases' must be 1 to 10, got {phases!r}")
    if not scenarios["disturbed"].disturbance.enabled:
        raise ConfigError(f"{path}: field 'study.disturbed': scenario "
                          f"{scenarios['disturbed'].name!r} has no disturbance")
    opt = f.table("optimizer")
    population, maxiter = opt.get("population", int, 16), opt.get("maxiter", int, 7)
    seed = opt.seed("seed", 1)
    opt.done()
    if population < 5:
        raise ConfigError(f"{path}: field 'optimizer.population' must be >= 5, got {population}")
    if maxiter < 0:
        raise ConfigError(f"{path}: field 'optimizer.maxiter' must be >= 0, got {maxiter}")
    table = f.table("terms", required=True)
    twin = scenarios["undisturbed"].plant_start_values()
    terms = tuple(_term(table.table(name), name, twin) for name in table.data)
    table.done()
    f.done()
    if not terms:
        raise ConfigError(f"{path}: field 'terms' is empty: no term to study")
    parameters = [p for t in terms for p in t.parameters]
    if len(set(parameters)) != len(parameters):
        twice = sorted(p for p in parameters if parameters.count(p) > 1)[0]
        raise ConfigError(f"{path}: parameter {twice!r} is in two terms")
    spec = GapSpec(terms, scenarios["undisturbed"], scenarios["disturbed"], phases, population,
                   maxiter, seed, path)
    plant = scenarios["undisturbed"].plant_parameters()
    for term in terms:
        for x in (term.low, term.high):
            try:
                plant.with_values(**plant_values(spec, {term.name: x}, twin))
            except ParameterError as exc:
                key = "factors" if term.relative else "range"
                raise ConfigError(f"{path}: field 'terms.{term.name}.{key}': at {x!r} the plant "
                                  f"is not valid: {exc}") from None
    return spec


def _scenario(study: Fields, case: str, path: Path) -> Scenario:
    name = study.get(case, str, case)
    candidate = Path(name)
    if candidate.suffix == ".toml" and not candidate.is_absolute():
        candidate = path.parent / candidate
        name = str(candidate) if candidate.is_file() else name
    return load_scenario(name)


def _term(f: Fields, name: str, twin: dict[str, Any]) -> Term:
    parameters = tuple(f.get("parameters", list, [name]))
    where = f"{f.source}: field '{f.where}"
    for p in parameters:
        if not isinstance(p, str) or p not in PARAMETER_NAMES:
            raise ConfigError(f"{where}': unknown plant parameter {p!r} "
                              f"(fmu_src/parameters.py lists them)")
    given = [key for key in ("range", "factors") if key in f.data]
    if len(given) != 1:
        raise ConfigError(f"{where}': give one of 'range' (absolute) or 'factors' (x the twin's value)")
    key = given[0]
    bounds = f.get(key, list)
    source = f.get("source", str)
    f.done()
    if len(bounds) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                   and math.isfinite(v) for v in bounds):
        raise ConfigError(f"{where}.{key}': must be two finite numbers [low, high], got {bounds!r}")
    low, high = (float(v) for v in bounds)
    if not low < high:
        raise ConfigError(f"{where}.{key}': need low < high, got {bounds!r}")
    term = Term(name, parameters, low, high, key == "factors", source)
    for x in (low, high):
        for p, value in term.values(x, twin).items():
            test, text = PARAMETER_RULES[p]
            if term.relative and twin[p] == 0:
                raise ConfigError(f"{where}.factors': {p} is 0 in the twin: a factor cannot move it")
            if not test(value):
                raise ConfigError(f"{where}.{key}': {p} = {value!r} at {x!r} is not a valid "
                                  f"value: must be {text}")
    return term


def plant_values(spec: GapSpec, point: dict[str, float], twin: dict[str, Any]) -> dict[str, float]:
    """The plant values of a configuration: each term of ``point`` (term name -> x) at its
    value, every other parameter of a term at the twin's; a static friction (not 0) below its
    axis' Coulomb level raised to it."""
    values = {p: twin[p] for p in spec.parameters}
    for term in spec.terms:
        if term.name in point:
            values.update(term.values(point[term.name], twin))
    for static, coulomb in FRICTION_PAIRS:
        fs, fc = values.get(static, twin[static]), values.get(coulomb, twin[coulomb])
        if 0 < fs < fc and static in values:
            values[static] = float(fc)
    return values
