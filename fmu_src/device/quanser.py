"""The Quanser SDK backend: a real Aero 2 on USB, or the virtual one of Quanser Interactive Labs.

It drives the Aero 2 through the Quanser HIL API (``quanser.hardware.HIL``) with immediate
I/O, one exchange per step: reload the watchdog, read the encoders and the rate channels,
write the motor voltages. The Aero 2's own watchdog zeroes the motors and drops the enables
when the steps stop coming, so a hung slave cannot leave the rotors running.

The SDK is imported only in :meth:`QuanserBackend.open`: it is not on PyPI, and the rest of
the project (and its tests) must work without it.
"""
from __future__ import annotations

import contextlib
import math
import time
from array import array
from collections.abc import Callable
from typing import Any

from .backend import Backend, DeviceError, LinkStats, SensorReading, clamp_voltage

BOARD_TYPE = "quanser_aero2_usb"
"""HIL board type of the Aero 2."""
DEFAULT_BOARD_ID = "0"
"""Board identifier used for an empty address: the first Aero 2 on USB."""
QLABS_BOARD_ID = "0@tcpip://localhost:18950"
"""Board identifier of the virtual Aero 2 in Quanser Interactive Labs (pass it as address)."""

MOTOR_CHANNELS = (0, 1)
"""Analog outputs: front (pitch) motor, rear (yaw) motor, V."""
ENABLE_CHANNELS = (0, 1)
"""Digital outputs: the two motor amplifier enables."""
ENCODER_CHANNELS = (2, 3)
"""Encoder inputs: pitch, yaw (counts)."""
RATE_CHANNELS = (14002, 14003)
"""Other inputs: pitch rate, yaw rate (counts/s)."""

SDK_MISSING = ("the Quanser SDK is not installed (quanser.hardware cannot be imported; it is not "
               "on PyPI): install the Quanser SDK (installer from quanser.com, or the releases of "
               "github.com/quanser/quanser_sdk), then pip-install the Python wheels it ships")


class QuanserBackend(Backend):
    """An Aero 2 behind the Quanser SDK.

    Parameters are those of :class:`~fmu_src.device.backend.Backend`; ``address`` is the HIL
    board identifier (empty: ``"0"``, the first Aero 2 on USB; :data:`QLABS_BOARD_ID` for
    Quanser Interactive Labs).
    """

    name = "quanser"

    # Class defaults so that safe_stop() and round_trip() work before any open().
    _card: Any = None
    _round_trip: float = math.nan
    _watchdog_running = False

    def open(self) -> None:
        """Open the board with the motors at 0 V and disabled, and start its watchdog.

        Raises
        ------
        DeviceError
            The SDK is missing, or the board refused a call (the card is then safely closed).
        """
        try:
            from quanser import hardware
        except (ImportError, OSError) as ex:  # OSError: SDK wheels present, native hil library not
            raise DeviceError(f"{SDK_MISSING} ({ex})") from ex
        self.safe_stop()  # a second open() must not leak the first card with its motors live
        self._hil_error = hardware.HILError
        self._board_id = self.address or DEFAULT_BOARD_ID
        self.stats = LinkStats()
        # Channel lists and buffers are allocated once: exchange() runs at 500 Hz and the SDK
        # fills the read buffers in place. 'I' is t_uint32, 'i' t_int32, 'b' t_boolean, 'd' double.
        self._motor_ch = array("I", MOTOR_CHANNELS)
        self._enable_ch = array("I", ENABLE_CHANNELS)
        self._encoder_ch = array("I", ENCODER_CHANNELS)
        self._rate_ch = array("I", RATE_CHANNELS)
        self._volts = array("d", [0.0, 0.0])
        self._enables = array("b", [0, 0])
        self._counts = array("i", [0, 0])
        self._rates = array("d", [0.0, 0.0])
        self._enabled = False

        card = hardware.HIL()
        self._call(card.open, BOARD_TYPE, self._board_id)
        self._card = card  # only now is there something for safe_stop() to stop
        # A watchdog that expired in a previous run blocks all output until cleared (QUARC's
        # generated code clears it right after opening, and ignores "nothing to clear").
        with contextlib.suppress(self._hil_error):
            card.watchdog_clear()
        self._call(card.write_analog, self._motor_ch, len(self._motor_ch), self._volts)
        self._call(card.write_digital, self._enable_ch, len(self._enable_ch), self._enables)
        if self.zero_encoders:
            self._call(card.set_encoder_counts, self._encoder_ch, len(self._encoder_ch),
                       array("i", [0, 0]))
        # On expiry the board itself drives 0 V and pulls the enables low: the last line of
        # defence when this process hangs or dies between exchanges.
        self._call(card.watchdog_set_analog_expiration_state, self._motor_ch,
                   len(self._motor_ch), array("d", [0.0, 0.0]))
        self._call(card.watchdog_set_digital_expiration_state, self._enable_ch,
                   len(self._enable_ch), array("i", [hardware.DigitalState.LOW] * 2))
        # Started with the first enabled exchange, not here: until then the motors are off,
        # and a host that pauses between initialisation and its first step must not find a
        # latched expiry.
        self._watchdog_running = False

    def exchange(self, Vp: float, Vy: float, enable: bool = True) -> SensorReading:
        """Reload the watchdog, read the sensors, then write the voltages (and enables).

        Parameters
        ----------
        Vp, Vy : float
            Front (pitch) and rear (yaw) motor voltages, V; clamped to +-v_max, NaN gives 0 V.
        enable : bool
            Motors enabled. When False both motors get 0 V whatever is asked.

        Returns
        -------
        SensorReading
            The sample read before this step's voltages were written (no device clock).

        Raises
        ------
        DeviceError
            The device is closed, its watchdog expired, or a call failed (it is then stopped).
        """
        card = self._card
        if card is None:
            raise DeviceError("device closed")
        start = time.perf_counter()
        enable = bool(enable)
        if enable and not self._watchdog_running:
            self._call(card.watchdog_start, self.watchdog_timeout)
            self._watchdog_running = True
        elif self._watchdog_running and not self._call(card.watchdog_reload):
            # The board has already zeroed the motors and refuses further I/O until cleared.
            self.safe_stop()
            raise DeviceError(f"Quanser Aero 2 ({self._board_id}): watchdog expired, no exchange "
                              f"for {self.watchdog_timeout} s; the motors were stopped")
        self._call(card.read_encoder, self._encoder_ch, len(self._encoder_ch), self._counts)
        self._call(card.read_other, self._rate_ch, len(self._rate_ch), self._rates)
        self._volts[0] = clamp_voltage(Vp, self.v_max) if enable else 0.0
        self._volts[1] = clamp_voltage(Vy, self.v_max) if enable else 0.0
        self._call(card.write_analog, self._motor_ch, len(self._motor_ch), self._volts)
        if enable != self._enabled:  # an extra USB transaction per step is not free at 500 Hz
            self._enables[0] = self._enables[1] = int(enable)
            self._call(card.write_digital, self._enable_ch, len(self._enable_ch), self._enables)
            self._enabled = enable
        self.stats.exchanges += 1
        self._round_trip = time.perf_counter() - start
        return SensorReading(self._counts[0], self._counts[1], self._rates[0], self._rates[1],
                             timestamp=math.nan)

    def safe_stop(self) -> None:
        """0 V, motors disabled, watchdog stopped and cleared, card closed.

        Idempotent and never raises; every call is tried even when an earlier one fails (an
        unplugged board or an expired watchdog refuses the writes, yet must still be closed).
        """
        # The card is forgotten only after the sequence: an interruption inside it leaves
        # the card set, so the next safe_stop (terminate, the exit hook) runs it again.
        card = self._card
        if card is None:
            return
        self._enabled = False
        self._volts[0] = self._volts[1] = 0.0
        self._enables[0] = self._enables[1] = 0
        with contextlib.suppress(Exception):
            card.write_analog(self._motor_ch, len(self._motor_ch), self._volts)
        with contextlib.suppress(Exception):
            card.write_digital(self._enable_ch, len(self._enable_ch), self._enables)
        with contextlib.suppress(Exception):
            card.watchdog_stop()
        with contextlib.suppress(Exception):
            card.watchdog_clear()
        with contextlib.suppress(Exception):
            card.close()
        self._card = None
        self._watchdog_running = False

    def round_trip(self) -> float:
        """Duration of the last exchange (reload, reads and writes), s; nan before the first."""
        return self._round_trip

    def _call(self, method: Callable[..., Any], *args: Any) -> Any:
        """``method(*args)``; an HILError stops the device and becomes a :class:`DeviceError`
        naming the call and the SDK's message."""
        try:
            return method(*args)
        except self._hil_error as ex:
            self.safe_stop()
            raise DeviceError(f"Quanser Aero 2 ({self._board_id}): {method.__name__} failed: "
                              f"{ex.get_error_message()}") from ex
