"""Exceptions of the co-simulation master. Each subclasses a built-in exception.

The command line prints any of them as one line (``error: ...``) and exits non-zero; with
``--debug`` it shows the traceback too.
"""
from fmu_src.exceptions import ParameterError


class ConfigError(ValueError):
    """A scenario, system or study file (or a command-line option) is invalid; the message
    names the file and the field."""


class FMUError(RuntimeError):
    """An FMU could not be loaded, or returned an error status; the message names the FMU."""


class BuildError(RuntimeError):
    """Building an FMU failed."""


__all__ = ["BuildError", "ConfigError", "FMUError", "ParameterError"]
