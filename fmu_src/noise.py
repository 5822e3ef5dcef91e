"""Band-limited white noise with the semantics of Simulink's block of that name.

A Gaussian sample is drawn every ``sample_time`` seconds and held; its variance is
``power / sample_time`` (so the power spectral density is ``power`` up to about
1/(2 sample_time) Hz). The sequence is seeded; Simulink's own sequence cannot be matched,
its statistics can.
"""
from __future__ import annotations

import math

import numpy as np

from .exceptions import ParameterError


def noise_std(power: float, sample_time: float) -> float:
    """Standard deviation of the held samples, sqrt(power / sample_time)."""
    return math.sqrt(power / sample_time)


def noise_power(std: float, sample_time: float) -> float:
    """The noise power that gives held samples of standard deviation ``std``."""
    return std * std * sample_time


def lag_std_ratio(sample_time: float, tau: float) -> float:
    """Standard deviation of held white noise (each sample held for ``sample_time`` s)
    after a first-order lag of time constant ``tau`` (s), over its input's: the time
    average of the stationary variance.

    With alpha = exp(-T / tau), the lag's output at the hold instants has variance
    sigma^2 (1 - alpha) / (1 + alpha); inside a hold y = a y_k + (1 - a) u_k with
    a = exp(-s / tau), so averaging over s in [0, T] with m1 = mean(a) =
    tau (1 - alpha) / T and m2 = mean(a^2) = tau (1 - alpha^2) / (2 T) gives
    var / sigma^2 = m2 (1 - alpha) / (1 + alpha) + 1 - 2 m1 + m2. 1 without a lag.
    """
    if tau <= 0.0:
        return 1.0
    alpha = math.exp(-sample_time / tau)
    m1 = tau * (1.0 - alpha) / sample_time
    m2 = tau * (1.0 - alpha * alpha) / (2.0 * sample_time)
    return math.sqrt(m2 * (1.0 - alpha) / (1.0 + alpha) + 1.0 - 2.0 * m1 + m2)


RELATIVE_TO = ("rms", "peak")
"""What a disturbance given as a ``scale`` is a fraction of (:func:`scale_base`)."""
PEAK_SIGMAS = 3.0
"""A Gaussian noise's amplitude, in standard deviations (99.7 % of its samples)."""


def scale_base(voltage: np.ndarray, relative_to: str) -> float:
    """The noise std (V) that a disturbance ``scale`` of 1 gives on a motor whose voltage
    in the undisturbed run is ``voltage``: the paper's "10 % of the control signal", made
    exact one of two ways.

    ``rms``: the noise's standard deviation is ``scale`` times the voltage's RMS.
    ``peak``: the noise's amplitude (:data:`PEAK_SIGMAS` standard deviations) is ``scale``
    times the voltage's peak |V|.
    """
    v = np.asarray(voltage, dtype=float)
    return scale_from_statistics(float(np.mean(v * v)), float(np.max(np.abs(v))), relative_to)


def scale_from_statistics(mean_square: float, peak_abs: float, relative_to: str) -> float:
    """:func:`scale_base` from the voltage's mean square (V^2) and peak |V| (V), which a
    run can sum as it goes."""
    if relative_to == "rms":
        return math.sqrt(mean_square)
    if relative_to == "peak":
        return peak_abs / PEAK_SIGMAS
    raise ParameterError(f"disturbance relative_to = {relative_to!r}: choose "
                         f"{' or '.join(RELATIVE_TO)}")


class BandLimitedWhiteNoise:
    """Seeded, held Gaussian noise on several channels.

    Parameters
    ----------
    std : sequence of float
        Standard deviation per channel (V for the motor disturbances).
    sample_time : float
        Hold time of each sample, s.
    seed : int
        Seed of the generator (numpy PCG64).
    duration : float
        Time span to cover, s.
    """

    def __init__(self, std: "list[float] | tuple[float, ...]", sample_time: float,
                 seed: int, duration: float) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0):
            raise ParameterError(f"noise sample_time = {sample_time!r} must be > 0")
        if any(not (math.isfinite(s) and s >= 0) for s in std):
            raise ParameterError(f"noise std = {list(std)!r} must be >= 0")
        self.std = np.asarray(std, dtype=float)
        self.sample_time = float(sample_time)
        self.seed = int(seed)
        count = int(math.floor(duration / sample_time + 1e-9)) + 1
        rng = np.random.default_rng(self.seed)
        self.samples = rng.standard_normal((count, len(self.std))) * self.std

    def at_times(self, times: np.ndarray) -> np.ndarray:
        """The held values at ``times`` (s), shape (len(times), channels)."""
        index = np.floor(np.asarray(times) / self.sample_time + 1e-9).astype(int)
        return self.samples[np.clip(index, 0, len(self.samples) - 1)]
