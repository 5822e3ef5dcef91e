"""The named codes of an FMU's choice parameters, from its model description's vendor
annotation: what lets a scenario file say ``method = "levant"`` for an Integer parameter.

The project's FMUs declare their choice parameters as Integers (every SSP tool sets those;
not every one sets a String or an Enumeration) and name the codes in a ``Tool`` annotation
(:data:`fmu_slave.annotations.CHOICES_TOOL`). An FMU without the annotation has no choices:
its Integers take numbers only.
"""
from __future__ import annotations

import functools
import os
import zipfile
from pathlib import Path
from xml.etree import ElementTree

from fmu_slave.annotations import CHOICES_TOOL


def choices_of(fmu: str | Path) -> dict[str, tuple[str, ...]]:
    """Variable name -> the names of its codes 1, 2, ... for every choice parameter of the
    FMU file ``fmu`` (empty when it declares none, or its description cannot be read: the
    caller's own reading of the FMU reports that)."""
    path = Path(fmu)
    try:
        info = os.stat(path)
    except OSError:
        return {}
    return _read(str(path), info.st_mtime_ns, info.st_size)


@functools.lru_cache(maxsize=64)
def _read(path: str, _mtime_ns: int, _size: int) -> dict[str, tuple[str, ...]]:
    # Keyed by the file's time and size, so that a rebuilt FMU is read again.
    try:
        with zipfile.ZipFile(path) as archive:
            root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ElementTree.ParseError):
        return {}
    result = {}
    for variable in root.iterfind(f"VendorAnnotations/Tool[@name='{CHOICES_TOOL}']/Choices/Variable"):
        items = sorted(variable.iterfind("Item"), key=lambda item: int(item.get("value", "0")))
        result[variable.get("name")] = tuple(item.get("name") for item in items)
    return result


def code_of(variable: str, value: str, choices: tuple[str, ...]) -> int:
    """The code of the option ``value`` of ``variable`` (named for messages), or ValueError
    with one line naming the options and the nearest one."""
    if value in choices:
        return choices.index(value) + 1
    import difflib

    nearest = difflib.get_close_matches(value, choices, 1)
    hint = f" (did you mean {nearest[0]!r}?)" if nearest else ""
    raise ValueError(f"{variable} = {value[:40]!r}: not one of "
                     f"{', '.join(repr(c) for c in choices)}{hint}")
