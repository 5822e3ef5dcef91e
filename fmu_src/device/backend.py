"""The interface of an Aero 2 device, and the conversions every backend shares.

Call sequence (the HIL slave follows it; a backend may rely on it)::

    device = SomeBackend(address, watchdog_timeout, v_max)
    device.open()                      # connect; motors disabled, 0 V
    reading = device.exchange(0.0, 0.0, enable=False)   # first sample (initial outputs)
    loop: reading = device.exchange(Vp, Vy)             # write voltages, read sensors
    device.safe_stop()                 # 0 V, motors disabled, watchdog off, closed

``safe_stop`` may be called at any point, more than once, and never raises: it is what
terminate, every error path and interpreter exit call.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

PITCH_COUNTS_PER_REV = 2880
"""Aero 2 pitch encoder, counts per revolution (user manual)."""
YAW_COUNTS_PER_REV = 4096
"""Aero 2 yaw encoder, counts per revolution (user manual)."""
HARDWARE_V_MAX = 24.0
"""The Aero 2 amplifier's limit, V: no backend ever writes more, whatever it is asked."""

_TWO_PI = 2.0 * math.pi


class DeviceError(RuntimeError):
    """The device cannot be reached, refused a call, or stopped answering."""


@dataclass(frozen=True)
class SensorReading:
    """One sample of the Aero 2's sensors, in the device's own units.

    Attributes
    ----------
    pitch_counts, yaw_counts : int
        Encoder counts (pitch 2880, yaw 4096 per revolution).
    pitch_rate, yaw_rate : float
        Rates in counts/s (the Aero 2's "other" input channels 14002, 14003).
    timestamp : float
        Device time of the sample, s (nan when the device has no clock).
    """

    pitch_counts: int
    yaw_counts: int
    pitch_rate: float
    yaw_rate: float
    timestamp: float = math.nan

    def angles(self) -> tuple[float, float, float, float]:
        """(theta rad, psi rad, theta_dot rad/s, psi_dot rad/s)."""
        kp = _TWO_PI / PITCH_COUNTS_PER_REV
        ky = _TWO_PI / YAW_COUNTS_PER_REV
        return (self.pitch_counts * kp, self.yaw_counts * ky,
                self.pitch_rate * kp, self.yaw_rate * ky)


def counts_of(theta: float, psi: float) -> tuple[int, int]:
    """Encoder counts of the angles (rad): what the Aero 2's encoders read."""
    return (math.floor(theta * PITCH_COUNTS_PER_REV / _TWO_PI + 0.5),
            math.floor(psi * YAW_COUNTS_PER_REV / _TWO_PI + 0.5))


def rate_counts_of(theta_dot: float, psi_dot: float) -> tuple[float, float]:
    """Rates (rad/s) in counts/s."""
    return theta_dot * PITCH_COUNTS_PER_REV / _TWO_PI, psi_dot * YAW_COUNTS_PER_REV / _TWO_PI


def clamp_voltage(value: float, v_max: float) -> float:
    """``value`` limited to +-min(v_max, 24 V); NaN gives 0 V (never drive on garbage)."""
    limit = min(v_max, HARDWARE_V_MAX)
    if value != value:  # NaN
        return 0.0
    return limit if value > limit else -limit if value < -limit else value


@dataclass
class LinkStats:
    """What a backend counts about its link to the device (reset on open)."""

    exchanges: int = 0
    lost: int = 0
    """Exchanges that got no reply in time (the previous sample is reused)."""
    late: int = 0
    """Replies that arrived after their exchange had given up (dropped)."""


class Backend(ABC):
    """An Aero 2 the HIL slave can drive.

    Parameters
    ----------
    address : str
        Device address (backend-specific; empty for the default device).
    watchdog_timeout : float
        s. Without a successful exchange for this long the device zeroes its motors, and
        the backend reports the device as lost.
    v_max : float
        Voltage limit, V (at most 24 V).
    zero_encoders : bool
        Set the encoder counts to 0 on open (the Aero 2 at rest, level, defines zero).
    """

    name: str = "backend"

    def __init__(self, address: str, watchdog_timeout: float, v_max: float,
                 zero_encoders: bool = True) -> None:
        self.address = address
        self.zero_encoders = zero_encoders
        self.watchdog_timeout = watchdog_timeout
        self.v_max = min(v_max, HARDWARE_V_MAX)
        self.stats = LinkStats()

    @abstractmethod
    def open(self) -> None:
        """Connect, with the motors at 0 V and disabled. Raises :class:`DeviceError`."""

    @abstractmethod
    def exchange(self, Vp: float, Vy: float, enable: bool = True) -> SensorReading | None:
        """Write the voltages (clamped to +-v_max here) and read the sensors.

        Returns None when this exchange got no reading (a lost packet); raises
        :class:`DeviceError` when the device is gone (no reading for ``watchdog_timeout``).
        """

    @abstractmethod
    def safe_stop(self) -> None:
        """0 V to both motors, motors disabled, watchdog stopped, device closed. Idempotent;
        never raises."""

    def round_trip(self) -> float:
        """Duration of the last exchange, s."""
        return math.nan
