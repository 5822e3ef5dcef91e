"""Changes to a controller or to the loop around it, as data: the weakened controllers of a
study's power (``weakenings.toml`` beside this module, or a user's file of the same form) and
the ablations of the claims study.

A change is a table of FMU parameter values for the controller and for the plant; each value
is set as it is, or given as ``{factor = x}`` (x times the value it has in the scenario;
integers rounded) or ``{add = x}`` (that value plus x). It applies after the controller's
gains, so ``gamma_theta = 0.0`` removes a tuned gain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError
from cosim.tomlfile import Fields, read_toml
from fmu_src.parameters import INTEGER_PARAMETERS

from cosim.scenarios.scenario import Scenario

WEAKENINGS_FILE = Path(__file__).parent / "weakenings.toml"
RELATIVE = ("factor", "add")


@dataclass(frozen=True)
class Change:
    """Parameter values for the controller and the plant, some relative to the scenario's.

    Attributes
    ----------
    name : str
        What the change is called (a weakening's name, or a claim's ablation).
    description : str
        One line for tables.
    controller, plant : dict
        FMU parameter name -> a value, or ``("factor", x)`` / ``("add", x)``.
    """

    name: str
    description: str = ""
    controller: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)

    def apply(self, scenario: Scenario) -> Scenario:
        """``scenario`` with the change made over its values (the controller's gains
        already applied). Raises ConfigError for a relative change of a value the scenario
        does not have as a number."""
        controller = {**scenario.controller_values,
                      **self._resolved(self.controller, scenario.controller_start_values())}
        plant = {**scenario.plant_values,
                 **self._resolved(self.plant, scenario.plant_start_values())}
        return scenario.with_changes(controller_values=controller, plant_values=plant)

    def _resolved(self, values: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
        out = {}
        for name, value in values.items():
            if not isinstance(value, tuple):
                out[name] = value
                continue
            how, amount = value
            base = current.get(name)
            if isinstance(base, bool) or not isinstance(base, int | float):
                raise ConfigError(f"change {self.name!r}: {name} = {{{how} = {amount}}} needs a "
                                  f"number to start from; the scenario gives {base!r} (set the "
                                  f"value itself)")
            result = base * amount if how == "factor" else base + amount
            out[name] = int(round(result)) if name in INTEGER_PARAMETERS else float(result)
        return out


def read_change(f: Fields, name: str) -> Change:
    """A change from its table (``description``, ``[controller]``, ``[plant]``)."""
    description = f.get("description", str, "")
    tables = {role: _values(f.table(role)) for role in ("controller", "plant")}
    f.done()
    return Change(name, description, tables["controller"], tables["plant"])


def _values(f: Fields) -> dict[str, Any]:
    values = {}
    for key, value in f.data.items():
        where = f"{f.where}.{key}"
        if isinstance(value, dict):
            relative = Fields(value, f.source, where)
            kinds = [k for k in RELATIVE if k in value]
            if len(kinds) != 1:
                raise ConfigError(f"{f.source}: field {where!r} must be a value, {{factor = x}} "
                                  f"or {{add = x}}, got {value!r}")
            amount = relative.get(kinds[0], float)
            relative.done()
            if not math.isfinite(amount):
                raise ConfigError(f"{f.source}: field '{where}.{kinds[0]}' must be finite")
            values[key] = (kinds[0], amount)
        elif isinstance(value, bool | int | float | str):
            values[key] = value
        else:
            raise ConfigError(f"{f.source}: field {where!r} must be a number, a boolean, a "
                              f"string or {{factor = x}}, got {value!r}")
    return values


def load_weakenings(path: Path | str | None = None) -> dict[str, Change]:
    """The catalogue of weakened controllers: the shipped one, or the file at ``path``.

    Raises
    ------
    ConfigError
        Naming the file and the field, for anything that is not a change as above.
    """
    path = Path(path) if path is not None else WEAKENINGS_FILE
    if not path.is_file():
        raise ConfigError(f"{path}: weakenings file not found")
    data = read_toml(path)
    changes = {}
    for name in data:
        if not isinstance(data[name], dict):
            raise ConfigError(f"{path}: field {name!r} must be a table ([{name}]) of one weakening")
        changes[name] = read_change(Fields(data[name], path, name), name)
    if not changes:
        raise ConfigError(f"{path}: no weakening in it (a [NAME] table each)")
    return changes
