"""A plant's parameters as a parameter-set TOML file, the form ``load_parameter_set`` reads
(``--plant-set FILE``, a scenario's ``parameter_set = "FILE"``, ``--emulator-preset FILE``):
every parameter by name, in the order of :class:`~fmu_src.parameters.PlantParameters`,
with a comment per value where one is given."""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from cosim.master.results_file import replace_atomically
from fmu_src.parameters import INTEGER_PARAMETERS, PARAMETER_NAMES, PlantParameters


def _toml_value(name: str, value: float | int) -> str:
    if name in INTEGER_PARAMETERS:
        return str(int(value))
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(float(value))


def write_parameter_set(path: Path, params: PlantParameters, description: str,
                        header: Sequence[str] = (),
                        notes: Mapping[str, str] | None = None) -> Path:
    """Write ``params`` to ``path`` (put in place whole), ``header`` lines as comments first,
    then ``description`` and every parameter, each with its note from ``notes``."""
    notes = notes or {}
    values = params.as_dict()
    lines = [f"# {line}" for line in header]
    lines.append(f"description = {json.dumps(description)}")  # a JSON string is a TOML one
    width = max(len(n) for n in PARAMETER_NAMES)
    for name in PARAMETER_NAMES:
        line = f"{name:<{width}} = {_toml_value(name, values[name])}"
        if name in notes:
            line = f"{line:<{width + 26}} # {notes[name]}"
        lines.append(line)
    text = "\n".join(lines) + "\n"
    return replace_atomically(Path(path), lambda handle: handle.write(text))
