"""The hardware log format: what a lab writes from QUARC or from Quanser's Python HIL API,
and what every run of the project writes with ``--log FILE`` (docs/twin.md).

A log is a CSV file (UTF-8, commas):

- optional comment lines first, each starting with ``#``; one of the form ``# key: value``
  is metadata (the project writes what produced the run, :mod:`cosim.logs.provenance`);
- a header row naming every column with its unit in brackets: ``theta [rad]``;
- one row per sample.

Required columns: ``t [s]``, ``Vp [V]``, ``Vy [V]``, ``theta [rad]``, ``psi [rad]``;
optional: ``theta_ref [rad]``, ``psi_ref [rad]``, ``theta_dot [rad/s]``, ``psi_dot [rad/s]``.
The order is free and other columns are ignored (they are not even read as numbers).
Refused, each in one line that names the row or the column: a missing required column, a
known column without its unit or in another one, a column named twice, a row with a cell
too many or too few, a cell of a known column that is not a finite number, a time that
does not increase, fewer than two rows.
"""
from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.exceptions import ConfigError
from cosim.master.results_file import replace_atomically

REQUIRED = {"t": "s", "Vp": "V", "Vy": "V", "theta": "rad", "psi": "rad"}
"""Required columns and their units."""
OPTIONAL = {"theta_ref": "rad", "psi_ref": "rad", "theta_dot": "rad/s", "psi_dot": "rad/s"}
"""Optional columns and their units."""
COLUMNS = {**REQUIRED, **OPTIONAL}
"""Every column a log is read for, in the order the project writes them."""
_HEADER_CELL = re.compile(r"^(?P<name>.*?)\s*\[(?P<unit>[^\]]*)\]$")
_INCOMPLETE = "incomplete"


@dataclass(frozen=True)
class Log:
    """A log read by :func:`read_log`.

    Attributes
    ----------
    path : Path
        The file it was read from.
    columns : dict
        The known columns the file has (:data:`COLUMNS` names), float arrays of one value
        per sample: ``t`` s, ``Vp``, ``Vy`` V, angles rad, rates rad/s.
    comments : tuple of str
        The comment lines, without ``#`` and the space after it.
    metadata : dict
        The ``key: value`` comments, by key.
    """

    path: Path
    columns: dict[str, np.ndarray]
    comments: tuple[str, ...] = ()
    metadata: dict[str, str] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def has(self, name: str) -> bool:
        """Whether the log has the column ``name``."""
        return name in self.columns

    @property
    def t(self) -> np.ndarray:
        """Sample times, s."""
        return self.columns["t"]

    @property
    def duration(self) -> float:
        """s from the first sample to the last."""
        return float(self.t[-1] - self.t[0])

    @property
    def step(self) -> float:
        """The median sample interval, s."""
        return float(np.median(np.diff(self.t)))


def read_log(path: Path | str) -> Log:
    """Read and check a log (the format of the module docstring).

    Raises
    ------
    ConfigError
        One line naming the file and the row (its data row number and file line) or the
        column at fault.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a spreadsheet's byte-order mark
    except FileNotFoundError:
        raise ConfigError(f"{path}: log file not found") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file ({exc.reason} at byte "
                          f"{exc.start})") from None
    lines = text.split("\n")
    comments, first = [], 0
    while first < len(lines) and (lines[first].startswith("#") or not lines[first].strip()):
        if lines[first].startswith("#"):
            comments.append(lines[first][1:].strip())
        first += 1
    if first == len(lines):
        raise ConfigError(f"{path}: no header row (a log is '#' comments, then a header row "
                          f"naming the columns with units, e.g. 't [s]', then one row per sample)")
    metadata = _metadata(comments)
    rows = lines[first + 1:]
    killed = metadata.get("status", "").startswith(_INCOMPLETE)
    if killed and rows and rows[-1] and not text.endswith("\n"):
        rows = rows[:-1]  # a run killed mid-row: its last row may be cut short
    where = _header(path, lines[first], first + 1)
    count = len(next(csv.reader([lines[first]])))
    values: dict[str, list[float]] = {name: [] for name in where}
    number = 0
    for offset, line in enumerate(rows):
        if not line.strip():
            continue
        line_no = first + 2 + offset
        number += 1
        if line.startswith("#"):
            raise ConfigError(f"{path}: line {line_no}: a comment after the header (comments go "
                              f"before the header row)")
        cells = next(csv.reader([line]))
        if len(cells) != count:
            raise ConfigError(f"{path}: row {number} (line {line_no}) has {len(cells)} cells, "
                              f"the header {count}")
        for name, index in where.items():
            values[name].append(_number(path, cells[index], number, line_no, name))
    if number < 2:
        raise ConfigError(f"{path}: {number} row{'s' if number != 1 else ''} of samples: a log "
                          f"needs at least 2")
    columns = {name: np.array(v) for name, v in values.items()}
    _check_time(path, columns["t"], rows, first)
    return Log(path, columns, tuple(comments), metadata)


def _metadata(comments: Iterable[str]) -> dict[str, str]:
    found = {}
    for comment in comments:
        key, sep, value = comment.partition(":")
        if sep and key.strip() and " " not in key.strip():
            found.setdefault(key.strip(), value.strip())
    return found


def _header(path: Path, line: str, line_no: int) -> dict[str, int]:
    """The known columns of a header line, by name, with their cell index."""
    where: dict[str, int] = {}
    for index, cell in enumerate(next(csv.reader([line]))):
        cell = cell.strip()
        match = _HEADER_CELL.match(cell)
        name = match["name"].strip() if match else cell
        if name not in COLUMNS:
            continue  # another column: ignored, whatever it holds
        unit = COLUMNS[name]
        if match is None:
            raise ConfigError(f"{path}: line {line_no}: column {index + 1} '{cell}' has no unit: "
                              f"name it '{name} [{unit}]'")
        if match["unit"].replace(" ", "") != unit:
            raise ConfigError(f"{path}: line {line_no}: column '{cell}' is in [{match['unit']}]: "
                              f"{name} must be in {unit} ('{name} [{unit}]')")
        if name in where:
            raise ConfigError(f"{path}: line {line_no}: column '{name}' appears twice "
                              f"(columns {where[name] + 1} and {index + 1})")
        where[name] = index
    missing = [f"'{n} [{u}]'" for n, u in REQUIRED.items() if n not in where]
    if missing:
        raise ConfigError(f"{path}: line {line_no}: missing required column"
                          f"{'s' if len(missing) > 1 else ''} {', '.join(missing)} (the header "
                          f"row must name t [s], Vp [V], Vy [V], theta [rad], psi [rad])")
    return where


def _number(path: Path, cell: str, row: int, line_no: int, name: str) -> float:
    where = f"{path}: row {row} (line {line_no}), column '{name} [{COLUMNS[name]}]'"
    try:
        value = float(cell)
    except ValueError:
        raise ConfigError(f"{where}: {cell.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {cell.strip()!r} is not a finite number")
    return value


def _check_time(path: Path, t: np.ndarray, rows: Sequence[str], first: int) -> None:
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        row = int(bad[0]) + 2  # the data row (1-based) whose time does not increase
        numbered = [i for i, line in enumerate(rows) if line.strip()]
        line_no = first + 2 + numbered[row - 1]
        raise ConfigError(f"{path}: row {row} (line {line_no}): t = {float(t[row - 1])!r} s is "
                          f"not after the previous row's {float(t[row - 2])!r} s (time must "
                          f"increase)")


def header_line(names: Sequence[str]) -> str:
    """The header row of a log with the columns ``names`` (known ones, or ``name [unit]``
    already formatted), without its newline."""
    return ",".join(f"{n} [{COLUMNS[n]}]" if n in COLUMNS else n for n in names)


def format_rows(columns: Sequence[np.ndarray]) -> str:
    """Rows of a log, one per sample, with the shortest text that reads back as the same
    float (``repr``), each ending with a newline."""
    return "".join(",".join(map(repr, row)) + "\n" for row in np.column_stack(columns).tolist())


def write_log(path: Path | str, columns: Mapping[str, np.ndarray],
              comments: Sequence[str] = ()) -> Path:
    """Write a log of ``columns`` (by :data:`COLUMNS` name, ``t`` and the required ones
    included) with ``comments`` before the header; the file is put in place whole.

    Raises
    ------
    ValueError
        If a required column is missing or the columns differ in length.
    """
    missing = [n for n in REQUIRED if n not in columns]
    if missing:
        raise ValueError(f"write_log: missing required column(s) {missing}")
    names = [n for n in COLUMNS if n in columns] + [n for n in columns if n not in COLUMNS]
    arrays = [np.asarray(columns[n], dtype=float) for n in names]
    if len({len(a) for a in arrays}) != 1:
        raise ValueError("write_log: the columns differ in length")
    buffer = io.StringIO()
    for comment in comments:
        buffer.write(f"# {comment}\n")
    buffer.write(header_line(names) + "\n")
    buffer.write(format_rows(arrays))
    text = buffer.getvalue()
    return replace_atomically(Path(path), lambda handle: handle.write(text))
