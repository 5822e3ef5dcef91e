"""Ctrl-C inside an FMI call: the calls pythonfmu makes into a slave, and the wrapper that
turns a KeyboardInterrupt in one of them into an FMI error instead of letting it into
pythonfmu (:class:`fmu_slave.guarded.GuardedSlave` wraps its own calls and a subclass's)."""
from __future__ import annotations

import functools
import math

ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
                "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
                "set_real", "set_integer", "set_boolean", "set_string")
"""The FMI calls pythonfmu makes into a slave."""
_INTERRUPTED_VALUES = {"get_real": math.nan, "get_integer": 0, "get_boolean": False,
                       "get_string": ""}


SELF_GUARDED = ("do_step", "get_real", "set_real")
"""GuardedSlave's own versions of these catch the KeyboardInterrupt in their body."""


def interruptible(name: str, method):
    """``method`` that turns a KeyboardInterrupt into an FMI error instead of letting it
    into pythonfmu: Ctrl-C lands in whatever Python code runs, often an FMU's, and a
    KeyboardInterrupt raised back into pythonfmu crashed the host (SIGSEGV, measured)."""
    @functools.wraps(method)
    def guarded(self, *args):
        try:
            return method(self, *args)
        except KeyboardInterrupt:
            if name in _INTERRUPTED_VALUES:
                return self._interrupted(name, [_INTERRUPTED_VALUES[name]] * len(args[0]))
            return self._interrupted(name, False if name == "do_step" else None)
    return guarded
