"""Stand-in for the Quanser SDK module ``quanser.hardware`` (tests only; no hardware, no SDK).

It mirrors what :mod:`fmu_src.device.quanser` uses of the real module (the ``HIL`` class of
the SDK's ``quanser/hardware/hil.py``, ``HILError``, ``DigitalState``): the same method names
and argument order ``(channels, num_channels, buffer)``, read buffers filled in place, and an
``HILError`` with ``get_error_message()`` for every failure, as the SDK raises on a negative
return code.

Every call is appended to :data:`CALLS` as ``(method_name, args)``, the arguments converted to
plain Python values (arrays become lists, enum members ints) as they were at the call. The
knobs below set what the "device" answers; :func:`reset` restores them all.
"""
from __future__ import annotations

from enum import IntEnum
from typing import Any

CALLS: list[tuple[str, tuple[Any, ...]]] = []
"""Every HIL call made, in order."""
ENCODER_COUNTS: dict[int, int] = {}
"""Encoder channel -> counts that ``read_encoder`` returns (missing channels read 0)."""
OTHER_VALUES: dict[int, float] = {}
"""Other channel -> value that ``read_other`` returns (missing channels read 0.0)."""
FAIL: dict[str, str] = {}
"""Method name -> error message: that method raises ``HILError`` (after being recorded)."""
WATCHDOG_EXPIRED = False
"""When True, ``watchdog_reload`` reports that the watchdog had expired (returns False)."""


def reset() -> None:
    """Forget all calls and restore every knob."""
    global WATCHDOG_EXPIRED
    CALLS.clear()
    ENCODER_COUNTS.clear()
    OTHER_VALUES.clear()
    FAIL.clear()
    WATCHDOG_EXPIRED = False


class HILError(Exception):
    """The SDK's error; the real one carries an error code, this one the message itself."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self._message = message

    def get_error_message(self) -> str:
        """The error's text, as the real ``HILError.get_error_message``."""
        return self._message


class DigitalState(IntEnum):
    """The SDK's digital output states (values of the C enum ``t_digital_state``)."""

    LOW = 0
    HIGH = 1
    TRISTATE = 2
    NO_CHANGE = 3


def _plain(value: Any) -> Any:
    if isinstance(value, (str, bytes)):
        return value
    if hasattr(value, "__len__"):
        return [_plain(v) for v in value]
    if isinstance(value, IntEnum):
        return int(value)
    return value


class HIL:
    """Stand-in for ``quanser.hardware.HIL``: a card that answers from the module's knobs."""

    def __init__(self, card_type: str | None = None, card_identifier: str | None = None) -> None:
        self._open = False
        if card_type is not None or card_identifier is not None:
            self.open(card_type, card_identifier)

    def _call(self, name: str, *args: Any, needs_open: bool = True) -> None:
        CALLS.append((name, tuple(_plain(a) for a in args)))
        if name in FAIL:
            raise HILError(FAIL[name])
        if needs_open and not self._open:  # the real SDK passes a NULL card and gets an error
            raise HILError("invalid card handle")

    # Configuration

    def open(self, card_type: str, card_identifier: str) -> None:
        self._call("open", card_type, card_identifier, needs_open=False)
        self._open = True

    def close(self) -> None:
        self._call("close", needs_open=False)
        self._open = False

    def set_encoder_counts(self, channels, num_channels: int, buffer) -> None:
        self._call("set_encoder_counts", channels, num_channels, buffer)

    # Immediate I/O

    def read_encoder(self, channels, num_channels: int, buffer) -> None:
        self._call("read_encoder", channels, num_channels, buffer)
        for i in range(num_channels):
            buffer[i] = ENCODER_COUNTS.get(channels[i], 0)

    def read_other(self, channels, num_channels: int, buffer) -> None:
        self._call("read_other", channels, num_channels, buffer)
        for i in range(num_channels):
            buffer[i] = OTHER_VALUES.get(channels[i], 0.0)

    def write_analog(self, channels, num_channels: int, buffer) -> None:
        self._call("write_analog", channels, num_channels, buffer)

    def write_digital(self, channels, num_channels: int, buffer) -> None:
        self._call("write_digital", channels, num_channels, buffer)

    # Watchdog

    def watchdog_set_analog_expiration_state(self, channels, num_channels: int, voltages) -> None:
        self._call("watchdog_set_analog_expiration_state", channels, num_channels, voltages)

    def watchdog_set_digital_expiration_state(self, channels, num_channels: int, states) -> None:
        self._call("watchdog_set_digital_expiration_state", channels, num_channels, states)

    def watchdog_start(self, timeout: float) -> None:
        self._call("watchdog_start", timeout)

    def watchdog_reload(self) -> bool:
        """True if reloaded in time, False if the watchdog had expired (as the real SDK)."""
        self._call("watchdog_reload")
        return not WATCHDOG_EXPIRED

    def watchdog_stop(self) -> None:
        self._call("watchdog_stop")

    def watchdog_clear(self) -> None:
        self._call("watchdog_clear")
