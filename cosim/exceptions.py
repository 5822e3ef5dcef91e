"""Exceptions of the co-simulation master. Each subclasses a built-in exception.

The command line prints any of them as one line (``error: ...``) and exits non-zero; with
``--debug`` it shows the traceback too. This module imports nothing of the package, so
that every module can import it.
"""
from __future__ import annotations

from typing import Any

from fmu_src.exceptions import ParameterError


class ConfigError(ValueError):
    """A scenario, system or study file (or a command-line option) is invalid; the message
    names the file and the field."""


class FMUError(RuntimeError):
    """An FMU could not be loaded, or returned an error status; the message names the FMU."""


class NonFiniteValue(FMUError):
    """A recorded value is inf or NaN (the run diverged, or a value overflowed): the run
    ends there, incomplete, with the time and the variable; the rows up to that step are
    kept."""


class BuildError(RuntimeError):
    """Building an FMU failed."""


class StudyInterrupted(RuntimeError):
    """A study stopped before every run finished (a worker died, the cluster failed); the
    finished runs are on disk and ``--resume`` runs the rest."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a run; the slaves were terminated first. ``result`` (a
    :class:`cosim.master.runner.RunResult`) holds the steps recorded until then (marked
    incomplete when the stepping was cut short), for the caller to write."""

    def __init__(self, result: Any) -> None:
        super().__init__(result.error or "interrupted by the user after the run")
        self.result = result

    def __reduce__(self):
        return (type(self), (self.result,))


__all__ = ["BuildError", "ConfigError", "FMUError", "ParameterError", "RunInterrupted",
           "StudyInterrupted"]
