"""Exceptions raised by the model library.

They subclass built-in exceptions so that callers can catch them as ``ValueError``.
"""


class ParameterError(ValueError):
    """A parameter value, file or set is invalid; the message names the field."""
