"""What makes a plant slave a device in the loop.

A plant slave is a device in the loop when it declares the HIL diagnostics
(:data:`TIMING_LOCALS` and :data:`COUNTERS`), as ``Aero2HIL`` does; the master's
:class:`~cosim.master.observers.TimingRecorder` records them.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

TIMING_LOCALS = ("lateness", "round_trip")
"""Real locals of a HIL slave, read after every step (s)."""
COUNTERS = ("missed_deadlines", "lost_packets", "late_packets")
"""Integer locals of a HIL slave, read at the end."""


def is_device(slave: Any) -> bool:
    """Whether ``slave`` (a :class:`cosim.master.slave.Slave`, or anything with its
    ``variables`` mapping) is a device in the loop (declares the HIL diagnostics)."""
    return all(name in slave.variables for name in (*TIMING_LOCALS, *COUNTERS))


def declares_device(path: Path) -> bool:
    """Whether the FMU at ``path`` is a device in the loop (read from its model description)."""
    from fmpy import read_model_description

    try:
        names = {v.name for v in read_model_description(str(path), validate=False).modelVariables}
    except Exception:  # noqa: BLE001 - an unreadable FMU is reported when it is loaded
        return False
    return all(name in names for name in (*TIMING_LOCALS, *COUNTERS))


