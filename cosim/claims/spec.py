"""The claims file (``claims.toml`` beside this module, or a user's of the same form): each of
the paper's claims as a scenario, a figure, the claimed design and what it is set against."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError
from cosim.scenarios.controllers import CONTROLLERS
from cosim.scenarios.scenario import load_scenario
from cosim.tomlfile import Fields, read_toml

from .figures import Figure, figure
from .weakenings import Change, load_weakenings, read_change

CLAIMS_FILE = Path(__file__).parent / "claims.toml"
KINDS = ("ablation", "rival", "bound")
TERMS = ("passivity", "switching", "inertial", "coriolis")
"""The law's terms a claim can name for the excitation table (:mod:`.excitation`)."""
DRAWS = ("robustness_mc",)
"""Studies whose Monte Carlo plants a claim can draw."""


@dataclass(frozen=True)
class Claim:
    """One claim and its test (``claims.toml`` explains the fields)."""

    id: str
    claim: str
    paper: str
    scenario: str
    figure_name: str
    kind: str
    """``ablation``, ``rival`` or ``bound``."""
    ablation: Change | None = None
    rival: str | None = None
    bound: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    """Controller values for both arms, after their gains."""
    draws: str | None = None
    floor: float | None = None
    """The floor in the figure's unit (None: the figure's own; a % for ratio figures)."""
    term: str | None = None

    @property
    def figure(self) -> Figure:
        return figure(self.figure_name)

    @property
    def against(self) -> str:
        """What the claimed design is set against, for tables."""
        if self.kind == "ablation":
            return self.ablation.description or self.ablation.name
        if self.kind == "rival":
            return f"{self.rival} (its tunings)"
        return f"the paper's bound {self.bound:g}"


def load_claims(path: Path | str | None = None,
                weakenings: dict[str, Change] | None = None) -> list[Claim]:
    """Read a claims file; every field checked (scenarios loaded, figures and weakenings
    known), one line naming the file and the field for the first problem."""
    path = Path(path) if path is not None else CLAIMS_FILE
    data = read_toml(path)
    weakenings = weakenings if weakenings is not None else load_weakenings()
    f = Fields(data, path)
    items = f.get("claim", list)
    f.done()
    claims, seen = [], set()
    for i, item in enumerate(items):
        claim = _claim(Fields(item, path, f"claim[{i}]"), weakenings)
        if claim.id in seen:
            raise ConfigError(f"{path}: claim[{i}]: the id {claim.id!r} is used twice")
        seen.add(claim.id)
        claims.append(claim)
    if not claims:
        raise ConfigError(f"{path}: no [[claim]] in it")
    return claims


def _claim(f: Fields, weakenings: dict[str, Change]) -> Claim:
    where = f"{f.source}: {f.where}"
    ident = f.name("id", ...)
    scenario = f.get("scenario", str)
    load_scenario(scenario)  # known and valid, before any run
    figure(f.get("figure", str), where)
    given = [k for k in KINDS if k in f.data]
    if len(given) != 1:
        raise ConfigError(f"{where}: give exactly one of {', '.join(KINDS)} (got "
                          f"{', '.join(given) or 'none'})")
    kind = given[0]
    ablation = rival = bound = None
    if kind == "ablation":
        ablation = _ablation(f, weakenings, where)
    elif kind == "rival":
        rival = f.get("rival", str)
        if rival not in CONTROLLERS:
            raise ConfigError(f"{where}: rival {rival!r}: use one of {', '.join(CONTROLLERS)}")
    else:
        bound = f.get("bound", float)
        if not math.isfinite(bound):
            raise ConfigError(f"{where}: field 'bound' must be finite")
    draws = f.get("draws", str, None)
    if draws is not None and draws not in DRAWS:
        raise ConfigError(f"{where}: draws {draws!r}: use one of {', '.join(DRAWS)}")
    if draws is not None and kind == "bound":
        raise ConfigError(f"{where}: draws compare a design's degradation with another's: not "
                          f"with a bound")
    floor = f.get("floor", float, None)
    if floor is not None and not (math.isfinite(floor) and floor >= 0):
        raise ConfigError(f"{where}: field 'floor' must be finite and >= 0")
    term = f.get("term", str, None)
    if term is not None and term not in TERMS:
        raise ConfigError(f"{where}: term {term!r}: use one of {', '.join(TERMS)}")
    settings = f.get("controller", dict, {})
    for key, value in settings.items():
        if not isinstance(value, bool | int | float | str):
            raise ConfigError(f"{where}: field 'controller.{key}' must be a value, got {value!r}")
    claim = Claim(ident, f.get("claim", str), f.get("paper", str, ""), scenario,
                  f.get("figure", str), kind, ablation, rival, bound, dict(settings), draws,
                  floor, term)
    f.done()
    return claim


def _ablation(f: Fields, weakenings: dict[str, Change], where: str) -> Change:
    value = f.data["ablation"]
    f.get("ablation", (str, dict))
    if isinstance(value, str):
        if value not in weakenings:
            raise ConfigError(f"{where}: ablation {value!r} is not a weakening: use one of "
                              f"{', '.join(weakenings)} or a table")
        return weakenings[value]
    sub = f.table("ablation")
    name = sub.name("name", "ablation")
    return read_change(Fields({k: v for k, v in sub.data.items() if k != "name"}, sub.source,
                              sub.where), name)
