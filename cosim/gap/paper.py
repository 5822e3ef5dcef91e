"""The paper's hardware figures (``hardware.toml`` beside this module) and a configuration's
distance to them: the weighted RMS of the log ratios figure / paper, one-sided for the
figures the paper gives as bounds (the file's header states the rule and each reading)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.tomlfile import Fields, read_toml

from .figures import FIGURE_NAMES

HARDWARE_FILE = Path(__file__).parent / "hardware.toml"
CASES = ("undisturbed", "disturbed")
KINDS = ("level", "at_most")


@dataclass(frozen=True)
class Target:
    """One of the paper's hardware figures."""

    case: str
    figure: str
    """A name of :data:`cosim.gap.figures.FIGURE_NAMES`."""
    value: float
    kind: str
    """``level`` (the figure should be this) or ``at_most`` (a bound the paper gives)."""
    weight: float
    paper: str
    """The paper's words."""
    simulation: str = ""
    """The paper's simulation figure for contrast (its words; '' if none)."""

    @property
    def key(self) -> str:
        return f"{self.case}:{self.figure}"


def load_targets(path: Path = HARDWARE_FILE) -> tuple[Target, ...]:
    """Read the hardware figures strictly (one line naming the file and field on error)."""
    f = Fields(read_toml(path), path)
    entries = f.get("figure", list)
    f.done()
    targets = []
    for i, entry in enumerate(entries):
        e = Fields(entry, path, f"figure[{i}]")
        target = Target(e.get("case", str), e.get("figure", str), e.get("value", float),
                        e.get("kind", str), e.get("weight", float, 1.0), e.get("paper", str),
                        e.get("simulation", str, ""))
        e.done()
        where = f"{path}: field 'figure[{i}]"
        if target.case not in CASES:
            raise ConfigError(f"{where}.case': must be one of {', '.join(CASES)}, got {target.case!r}")
        if target.figure not in FIGURE_NAMES:
            raise ConfigError(f"{where}.figure': unknown figure {target.figure!r} (e.g. "
                              f"{FIGURE_NAMES[0]}, V.peak)")
        if target.kind not in KINDS:
            raise ConfigError(f"{where}.kind': must be one of {', '.join(KINDS)}, got {target.kind!r}")
        if not (math.isfinite(target.value) and target.value > 0):
            raise ConfigError(f"{where}.value': must be finite and > 0 (it is compared as a log "
                              f"ratio), got {target.value!r}")
        if not (math.isfinite(target.weight) and target.weight >= 0):
            raise ConfigError(f"{where}.weight': must be finite and >= 0, got {target.weight!r}")
        targets.append(target)
    if not any(t.weight > 0 for t in targets):
        raise ConfigError(f"{path}: no figure has a weight > 0: the distance would be empty")
    keys = [t.key for t in targets]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"{path}: figure {sorted(k for k in keys if keys.count(k) > 1)[0]!r} "
                          f"is given twice")
    return tuple(targets)


def log_ratio(target: Target, value: float, floor: float = 0.0) -> float:
    """ln(value / paper) (at least 0 for a bound), the value first raised to ``floor`` (its
    resolution: a settling time of 0 or an error within a count is that much, not 0); inf
    for nan (a failed run)."""
    if math.isnan(value):
        return math.inf
    r = math.log(max(value, floor, 1e-300) / target.value)
    return max(0.0, r) if target.kind == "at_most" else r


def distance(targets: tuple[Target, ...], figures: dict[str, dict[str, float]],
             floors: dict[str, dict[str, float]] | None = None) -> float:
    """The weighted RMS of the log ratios over the targets of weight > 0; ``figures`` and
    ``floors`` by case, then figure name. inf if a weighted figure is nan."""
    total = weights = 0.0
    for t in targets:
        if t.weight <= 0:
            continue
        floor = floors[t.case][t.figure] if floors else 0.0
        r = log_ratio(t, figures[t.case][t.figure], floor)
        if math.isinf(r):
            return math.inf
        total += t.weight * r * r
        weights += t.weight
    return math.sqrt(total / weights)
