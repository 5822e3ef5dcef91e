"""Strict reading of the project's TOML files: unknown keys and wrong types are errors that
name the file and the field."""
from __future__ import annotations

import difflib
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from .exceptions import ConfigError

NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
"""A plain name: what names a file or a component (no path separators, no '..')."""


MAX_FILE_BYTES = 16 * 2 ** 20
"""The largest TOML file read (16 MiB; the shipped ones are a few kB): a larger one is
refused before it is read (a 1 GiB file took 20 s and 2.1 GB to be refused)."""


def read_toml(path: Path) -> dict[str, Any]:
    """Parse ``path``; a missing, oversized or malformed file is a :class:`ConfigError`
    naming it."""
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: {size / 2 ** 20:.0f} MiB is no scenario, study, system or "
                          f"parameter file (at most {MAX_FILE_BYTES // 2 ** 20} MiB)")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None


def shown(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for an error line (a 401-digit
    integer is not echoed whole)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 12]}... ({len(text)} chars)"


class Fields:
    """Typed access to one table of a TOML file; :meth:`done` rejects keys nobody read."""

    def __init__(self, data: Any, source: Path, where: str = "") -> None:
        self.source = source
        self.where = where
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {where or 'file'} must be a table")
        self.data = data
        self._read: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        """The value of ``key`` checked against ``kind`` (ints are accepted as floats)."""
        self._read.add(key)
        if key not in self.data:
            if default is ...:
                typo = difflib.get_close_matches(key, [k for k in self.data if k not in self._read], 1)
                hint = f" (the file has {self._name(typo[0])!r}: a typo?)" if typo else ""
                raise ConfigError(f"{self.source}: missing field {self._name(key)!r}{hint}")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            try:
                value = float(value)
            except OverflowError:  # a 400-digit integer
                raise ConfigError(f"{self.source}: field {self._name(key)!r} is an integer of "
                                  f"{len(str(abs(value)))} digits, beyond any float") from None
        if isinstance(value, bool) and bool not in kinds:
            ok = False
        else:
            ok = isinstance(value, kinds)
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            raise ConfigError(f"{self.source}: field {self._name(key)!r} must be {names}, "
                              f"got {shown(value)}")
        return value

    def positive(self, key: str, default: Any = ...) -> float:
        """A float field that must be finite and > 0."""
        value = self.get(key, float, default)
        if not 0 < value < math.inf:
            raise ConfigError(f"{self.source}: field {self._name(key)!r} must be finite and > 0, "
                              f"got {shown(value)}")
        return value

    def name(self, key: str, default: str) -> str:
        """A string field used as a file or folder name: letters, digits, '_', '-', '.',
        not starting with '.' (nothing can reach outside the folder it names a file in)."""
        value = self.get(key, str, default)
        if not NAME.fullmatch(value):
            raise ConfigError(f"{self.source}: field {self._name(key)!r} must be a plain name "
                              f"(letters, digits, '_', '-', '.', not starting with '.'), "
                              f"got {shown(value)}")
        return value

    def seed(self, key: str, default: int) -> int:
        """An integer field that seeds a generator: 0 .. 2**63 - 1."""
        value = self.get(key, int, default)
        if not 0 <= value < 2**63:
            raise ConfigError(f"{self.source}: field {self._name(key)!r} must be an integer "
                              f"from 0 to 2**63 - 1, got {shown(value)}")
        return value

    def table(self, key: str, required: bool = False) -> "Fields":
        """A sub-table (empty when absent and not ``required``)."""
        value = self.get(key, dict, ... if required else {})
        return Fields(value, self.source, self._name(key))

    def done(self) -> None:
        """Raise for the first key that was never read: it is unknown."""
        for key in self.data:
            if key not in self._read:
                nearest = difflib.get_close_matches(key, sorted(self._read), 1)
                hint = f" (did you mean {self._name(nearest[0])!r}?)" if nearest else ""
                raise ConfigError(f"{self.source}: unknown field {self._name(key)!r}{hint}")


def resolve_shipped(name_or_path: str | Path, folder: Path, what: str,
                    names: list[str] | None = None) -> Path:
    """A ``.toml`` path (or any existing path), else the shipped ``folder/<name>.toml`` of
    one of ``names`` (default: every ``.toml`` there); an unknown name is a
    :class:`ConfigError` that lists the shipped ones."""
    candidate = Path(name_or_path)
    names = sorted(p.stem for p in folder.glob("*.toml")) if names is None else names
    # A shipped name is the shipped file, even where a folder of that name is here (a run's
    # output, ./undisturbed after `run --out .`): a name and a path are not confused.
    if candidate.suffix == ".toml" or candidate.is_file() or \
            (candidate.exists() and str(name_or_path) not in names):
        return candidate
    shipped = folder / f"{name_or_path}.toml"
    if str(name_or_path) not in names or not shipped.is_file():
        raise ConfigError(f"unknown {what} {str(name_or_path)!r}: use one of "
                          f"{', '.join(names)} or a .toml path")
    return shipped
