"""The emulator's own log (``python -m cosim emulator --log FILE``): what the virtual unit
applied and measured, on its own clock, in the hardware log format (docs/twin.md).

A lab's log of a real unit is written beside the unit (QUARC's To File on the target); this
is the emulator's equivalent. Its rows are the emulator's ticks from the first accepted
command on: ``t`` the model time, ``Vp``, ``Vy`` the voltages the model was driven by over
[t, t + 1/rate) (after the emulator's clamp and watchdog), ``theta``, ``psi`` the encoders
at t as the protocol reports them (counts from their zero, in rad). Whatever the client's
timing (a late master, lost packets), the log is what the model saw.

Rows are buffered and appended every :data:`FLUSH_ROWS` ticks and when the emulator stops,
each line whole, so a log cut short by a crash is still readable up to its last flush.
"""
from __future__ import annotations

import math
from pathlib import Path

from cosim.exceptions import ConfigError
from fmu_src.device.backend import PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV

from .format import header_line

FLUSH_ROWS = 250
"""Ticks between appends to the file (0.5 s at 500 Hz)."""
COLUMNS = ("t", "Vp", "Vy", "theta", "psi")
_PITCH_RAD = 2 * math.pi / PITCH_COUNTS_PER_REV
_YAW_RAD = 2 * math.pi / YAW_COUNTS_PER_REV


class EmulatorLog:
    """Appends the emulator's ticks to a log file; created empty (refused if it exists)."""

    def __init__(self, path: Path | str, comments: list[str]) -> None:
        self.path = Path(path)
        try:
            self._handle = self.path.open("x", encoding="ascii", newline="\n")
        except FileExistsError:
            raise ConfigError(f"--log {self.path}: exists; the emulator does not overwrite "
                              f"a log") from None
        except OSError as exc:
            raise ConfigError(f"--log {self.path}: {exc.strerror or exc}") from None
        header = "".join(f"# {line}\n" for line in comments) + header_line(COLUMNS) + "\n"
        self._handle.write(header)
        self._handle.flush()
        self._rows: list[str] = []

    def add(self, t: float, vp: float, vy: float, pitch_counts: int, yaw_counts: int) -> None:
        """One tick: the model time (s), the voltages over the tick (V), the encoders at t."""
        self._rows.append(f"{t!r},{vp!r},{vy!r},{pitch_counts * _PITCH_RAD!r},"
                          f"{yaw_counts * _YAW_RAD!r}\n")
        if len(self._rows) >= FLUSH_ROWS:
            self.flush()

    def flush(self) -> None:
        """Append the buffered rows to the file."""
        if self._rows:
            self._handle.write("".join(self._rows))
            self._handle.flush()
            self._rows.clear()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if not self._handle.closed:
            self.flush()
            self._handle.close()
