"""The Aero 2's sensors as the hardware reports them: encoder angles and rate channels.

On the Aero 2 nothing measures the rates directly. The board's rate channels (other-input
channels 14002 pitch and 14003 yaw, in counts/s) are derived from the same encoders, by a
method Quanser does not document. This project's assumption, stated once here: a rate
channel is the encoder's count difference over the last ``rate_window`` seconds divided by
the time it spans (a frequency measurement). It therefore reads the mean rate over that
window: a delay of about ``rate_window / 2`` and a resolution of one count per window,
(2 pi / counts) / rate_window rad/s (0.22 rad/s on pitch, 0.15 rad/s on yaw for 10 ms).
``rate_window = 0`` gives the exact rate (the plant's state), as a sensor-free model does.
A run's first sample has no history in the model, but the board has been counting before
the run starts: the first reading differences against the encoder one window earlier on
the state's initial motion (rate held), so a start in motion reads its rate from the first
sample, to one count per window.

The plant FMU, the emulator and the direct simulation all sample the sensors with
:class:`Aero2Sensors`, so every one of them reports the same numbers.
"""
from __future__ import annotations

import math

from .parameters import PlantParameters

TWO_PI = 2.0 * math.pi


def quantize(angle: float, counts_per_rev: int) -> float:
    """``angle`` (rad) as an encoder of ``counts_per_rev`` reads it (0: unchanged)."""
    if counts_per_rev <= 0:
        return angle
    resolution = TWO_PI / counts_per_rev
    return math.floor(angle / resolution + 0.5) * resolution


class Aero2Sensors:
    """Sample the encoders and the rate channels of a plant state.

    The rate channels need the encoder readings of the last ``rate_window`` seconds: call
    :meth:`measure` once per sample, in time order (:meth:`reset` starts again). The
    history is a flat tuple of floats (:attr:`history`), which an FMU saves in its state.

    Parameters
    ----------
    params : PlantParameters
        ``counts_pitch``, ``counts_yaw`` (0: exact angles), the encoders' zero offsets
        ``theta_enc_offset``, ``psi_enc_offset`` (rad, added before the counts) and
        ``rate_window`` (s, 0: exact rates) are used.
    """

    def __init__(self, params: PlantParameters) -> None:
        self.counts = (params.counts_pitch, params.counts_yaw)
        self.offsets = (params.theta_enc_offset, params.psi_enc_offset)
        """rad: what each encoder reads at the true zero angle."""
        self.window = params.rate_window
        self.history: tuple[float, ...] = ()
        """(t s, theta_enc rad, psi_enc rad) of the samples still needed, oldest first."""

    def reset(self) -> None:
        """Forget every earlier sample (a new run starts)."""
        self.history = ()

    def measure(self, state: tuple[float, ...], t: float) -> tuple[float, float, float, float]:
        """What the sensors report at ``t`` (s) for ``state``: (theta rad, psi rad,
        theta_dot rad/s, psi_dot rad/s), the last two being the rate channels in rad/s."""
        off_theta, off_psi = self.offsets
        theta = quantize(state[0] + off_theta, self.counts[0])
        psi = quantize(state[1] + off_psi, self.counts[1])
        if self.window <= 0.0:
            return theta, psi, state[2], state[3]
        if not self.history:  # the board counted before the run: the initial motion, held
            self.history = (t - self.window,
                            quantize(state[0] + off_theta - state[2] * self.window, self.counts[0]),
                            quantize(state[1] + off_psi - state[3] * self.window, self.counts[1]))
        samples = self.history + (t, theta, psi)
        # The base of the difference: the newest sample at least one window old.
        oldest_base = t - self.window * (1.0 - 1e-9)  # a window of k steps spans k steps
        start = 0
        while start + 3 < len(samples) and samples[start + 3] <= oldest_base:
            start += 3
        self.history = samples[start:]
        t_base, theta_base, psi_base = samples[start:start + 3]
        span = t - t_base
        return theta, psi, (theta - theta_base) / span, (psi - psi_base) / span
