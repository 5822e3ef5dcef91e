"""results.csv, written as the run goes, and files put in place whole.

A result file is a status line, a header with units (``theta [rad]``) and one row per
step. :class:`ResultFile` writes it while the run steps: the status line is first written
as ``incomplete`` and padded to :data:`STATUS_BYTES`, every chunk of rows is handed to the
operating system as soon as it is recorded (a killed process loses none of them), and only
once the last row is on disk (``fsync``) is the status line overwritten in place with the
run's own. A kill at any moment leaves a file that says ``incomplete`` and holds every row
flushed so far, or a complete one.

The file appears under its name only with its status line and header in it (written under a
private name, then renamed): there is no moment at which results.csv exists without saying
what it is. With a device in the loop the recording's sinks, this one included, run on a
thread of their own (:mod:`cosim.master.recording`).
"""
from __future__ import annotations

import csv
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from .recording import Layout

STATUS_BYTES = 512
"""Length of the status line without its newline; a longer status is cut short here (the
full error is in metrics.json)."""
UNFINISHED = ("incomplete: the run stopped before it finished this file (a kill, a crash, "
              "or still running); every row below was computed")


def _status_line(status: str) -> bytes:
    line = f"# status: {' '.join(status.split())}".encode("utf-8")  # one line, always
    if len(line) > STATUS_BYTES:
        line = line[:STATUS_BYTES - 3].decode("utf-8", "ignore").encode("utf-8") + b"..."
    return line.ljust(STATUS_BYTES) + b"\n"


class ResultFile:
    """Sink (:mod:`cosim.master.recording`): results.csv at ``path``, streamed; the lines of
    ``comments`` (without ``#``) go between the status line and the header.

    Raises OSError from :meth:`start` if the file cannot be created, and from :meth:`add`
    or :meth:`close` if it cannot be written (a full disk): the rows before stay in it,
    under the ``incomplete`` status.
    """

    def __init__(self, path: Path, comments: Sequence[str] = ()) -> None:
        self.path = Path(path)
        self.comments = [" ".join(c.splitlines()) for c in comments]  # one line each
        self._fd: int | None = None
        self._names: list[str] = []

    def start(self, layout: Layout) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._names = list(layout.names)
        header = ",".join(_csv_cell(f"{n} [{layout.units.get(n) or '1'}]") for n in self._names)
        partial = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            notes = "".join(f"# {c}\n" for c in self.comments).encode("utf-8")
            write_all(fd, _status_line(UNFINISHED) + notes + header.encode("utf-8") + b"\n")
            os.replace(partial, self.path)  # the descriptor now writes results.csv
        except BaseException:
            os.close(fd)
            partial.unlink(missing_ok=True)
            raise
        self._fd = fd

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        rows = np.column_stack([chunk[n] for n in self._names]).tolist()
        # repr: the shortest text that reads back as the same float (inf and nan as such).
        self._write("".join(",".join(map(repr, row)) + "\n" for row in rows).encode("ascii"))

    def close(self, status: str) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.fsync(fd)  # every row on disk before the file says what the run was
            os.pwrite(fd, _status_line(status), 0)
            os.fsync(fd)
        finally:
            os.close(fd)

    def _write(self, data: bytes) -> None:
        write_all(self._fd, data)


def write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte of ``data`` is written."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _csv_cell(text: str) -> str:
    return f'"{text.replace(chr(34), chr(34) * 2)}"' if any(c in text for c in ',"\n') else text


def read_result_csv(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """Read a result file: (columns by bare name, status). A last row cut short by a kill
    is left out."""
    with Path(path).open(encoding="utf-8", newline="") as handle:
        status = handle.readline().removeprefix("# status:").strip()
        header = next(csv.reader([handle.readline()]))
        lines = handle.read().split("\n")
    rows = [line for line in lines[:-1] if line]  # lines[-1]: "" or a row without its newline
    data = np.loadtxt(rows, delimiter=",", ndmin=2) if rows else np.zeros((0, len(header)))
    names = [h.rsplit(" [", 1)[0] for h in header]
    return {n: data[:, i] for i, n in enumerate(names)}, status


def ensure_writable_dir(path: Path) -> None:
    """Make the folder ``path`` and show it takes files (a probe written and removed), so that
    a run finds out before its first step; raises OSError if not."""
    path.mkdir(parents=True, exist_ok=True)
    probe = path / f".write-test-{os.getpid()}"
    probe.write_bytes(b"")
    probe.unlink()


def replace_atomically(path: Path, write: Callable[[TextIO], None], durable: bool = True) -> Path:
    """Write ``path`` through ``write(handle)`` under a private name in the same folder,
    push it to disk (unless not ``durable``: a refresh that the next one replaces), then
    rename it over ``path``: a kill, a full disk or an error while writing leaves the old
    file or none, never a cut-short one under the real name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with partial.open("w", newline="", encoding="utf-8") as handle:
            write(handle)
            handle.flush()
            if durable:
                os.fsync(handle.fileno())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path
