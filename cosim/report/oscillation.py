"""A sustained oscillation of a tracking error in the steady window: a limit cycle.

A run can keep its steady error within a bound while it oscillates: a loop pushed past its
phase margin (a rotor lag the controller does not model) settles on a limit cycle of
roughly constant amplitude, at its crossover frequency, here from about 0.2 Hz to a few Hz.
What a healthy run's error holds instead is the slow tracking error of the references
(0.05 Hz in the shipped scenarios), noise-driven broadband error and the steps that the
encoders' quantisation leaves. :class:`Oscillation` tells them apart and reports

- ``oscillation_frequency`` (rad/s): of the strongest component of the error between
  :data:`BAND` Hz, over the judged window;
- ``oscillation_amplitude`` (rad): the amplitude of the error at that frequency that is
  exceeded for 80 % of the judged window (:data:`QUANTILE`): the 20th percentile of its
  envelope. A sinusoid of amplitude A gives A; a burst or a decaying transient that fills
  less than 80 % of the window gives less than its peak; broadband noise spreads over the
  band and gives a small share of its RMS.

How, and why so:

1. The error passes, at every step from the run's first sample, a Butterworth band-pass
   of :data:`BAND` Hz with 4th-order skirts (started at rest on the first sample): the
   slow reference error is attenuated below the band as (f / 0.2 Hz)^4 (1/256 at 0.05 Hz),
   the start transient has died out by the steady window (its slowest pole decays as
   exp(-0.45 t)), and the band-pass is also the anti-alias filter of step 2.
2. Every k-th sample (k from the step, to about :data:`RATE` Hz) with t >= the scenario's
   ``steady_state_from`` (the window of ``steady_state_band``) is kept in a ring buffer of
   the last :data:`WINDOW` s: memory is bounded (500 numbers per axis at 25 Hz), whatever
   the run's length, and a stationary behaviour gives the same figure for every run whose
   steady window is longer than :data:`WINDOW`. The analysis needs the record as a whole
   (the frequency first, then the envelope at it), which a streaming filter bank could
   only approximate.
3. At the end: the frequency is the largest peak of the Hann-windowed, zero-padded
   spectrum of the record from max(0.2 Hz, 2 / record length) (two periods at least) to
   the band's top, refined by a parabola through the log magnitudes. The envelope is the
   amplitude of the sinusoid of that frequency fitted by least squares over each window of
   one period (a lock-in that is exact for a sinusoid, however few samples a period has),
   divided by the band-pass's gain at that frequency.

Limits: a reference of its own above 0.2 Hz leaves a periodic tracking error in the band,
which counts as an oscillation (the shipped margin studies track 0.05 Hz references); a
lightly damped loop that a strong disturbance keeps ringing is counted too, as it should
be when its ringing exceeds the threshold. nan when the run has no step in the steady
window, the record is shorter than two periods of the band's top, the step is too long
for the band (above 1 / (2.5 x 0.2 Hz)) or the error became nan.
"""
from __future__ import annotations

import math

import numpy as np

from .filters import SectionFilter, butterworth, gain_at

BAND = (0.2, 5.0)
"""Hz: where limit cycles of the Aero 2's loops lie, above the references' 0.05 Hz."""
RATE = 25.0
"""Hz: the record's sample rate is from this to twice it (every k-th step)."""
WINDOW = 20.0
"""s: the last part of the steady window that is judged."""
QUANTILE = 20.0
"""%: the amplitude reported is this percentile of the envelope over the window."""
PADDING = 8
"""Zero-padding factor of the spectrum (a grid 8 times finer than 1 / record length)."""
OSCILLATION_METRICS = ("oscillation_amplitude", "oscillation_frequency")
MAX_OSCILLATION = 0.01
"""rad: a sustained oscillation beyond this is a limit cycle: the default ``max_oscillation``
of margin studies and the default study's bound (:mod:`cosim.report.checks`); 6.5 yaw
counts (2 pi / 4096 rad each) or 4.6 pitch counts (2 pi / 2880). Measured on the disturbed lab scenario, 20 s, judged from 10 s, the
five controllers with their tuned gains (plant of 4d1e419): at the nominal plant (noise
seeds 1-4, steps 1-50 ms) and without rotor lag at most 5.3 mrad (PID, yaw, 3.5 counts); at
a rotor lag of 0.5 s, where every controller is on a limit cycle, at least 19.6 mrad (SMC,
yaw, 12.8 counts). The threshold is a factor of about 2 from either (docs/studies.md)."""


class Oscillation:
    """A sustained oscillation of one axis' error (the module docstring), fed chunk by chunk.

    Parameters
    ----------
    h : float
        s, the step between samples.
    steady_from : float
        s, the start of the judged window (the scenario's ``steady_state_from``).
    """

    def __init__(self, h: float, steady_from: float) -> None:
        self.h, self.steady_from = h, steady_from
        self.every = max(1, int(1.0 / (RATE * h) + 1e-9))
        self.rate = 1.0 / (self.every * h)
        self.top = min(BAND[1], 0.4 / h)  # below the Nyquist frequency of the step
        self.sos = butterworth(4, (BAND[0], self.top), 1.0 / h) if self.top > BAND[0] else None
        self.filter = SectionFilter(self.sos) if self.sos is not None else None
        self.seen = 0  # samples filtered so far: the decimation's phase
        self.ring = np.empty(max(1, int(round(WINDOW * self.rate))))
        self.kept = 0  # samples written into the ring (the latest at (kept - 1) % size)

    def add(self, t: np.ndarray, e: np.ndarray) -> None:
        """Feed the samples at times ``t`` (s) of the error ``e`` (rad)."""
        if self.filter is None or not len(e):
            return
        y = self.filter(e)
        first = (-self.seen) % self.every  # the chunk's first index on the decimation grid
        picked = slice(first, None, self.every)
        kept = y[picked][t[picked] >= self.steady_from]
        self.seen += len(e)
        for start in range(0, len(kept), len(self.ring)):  # a chunk longer than the ring
            part = kept[start:start + len(self.ring)]
            at = np.arange(self.kept, self.kept + len(part)) % len(self.ring)
            self.ring[at] = part
            self.kept += len(part)

    def record(self) -> np.ndarray:
        """The judged window's band-passed error, oldest first."""
        size = len(self.ring)
        if self.kept <= size:
            return self.ring[:self.kept].copy()
        return np.roll(self.ring, -(self.kept % size))

    def result(self) -> dict[str, float]:
        """``oscillation_amplitude`` (rad) and ``oscillation_frequency`` (rad/s)."""
        y = self.record()
        found = dominant(y, self.rate, self.top)
        if found is None:
            return dict.fromkeys(OSCILLATION_METRICS, math.nan)
        frequency, envelope = found
        gain = gain_at(self.sos, frequency, 1.0 / self.h)
        return {"oscillation_amplitude": float(np.percentile(envelope, QUANTILE)) / gain,
                "oscillation_frequency": 2.0 * math.pi * frequency}


def dominant(y: np.ndarray, rate: float, top: float) -> tuple[float, np.ndarray] | None:
    """The frequency (Hz) of the largest spectral peak of ``y`` (sampled at ``rate`` Hz)
    from max(BAND[0], 2 / its length) to ``top`` Hz, and the envelope of ``y`` at it
    (:func:`envelope`); None without such a frequency or with a non-finite sample."""
    n = len(y)
    if n < 4 or not np.all(np.isfinite(y)):
        return None
    length = n / rate
    nfft = PADDING * 2 ** math.ceil(math.log2(n))
    spectrum = np.abs(np.fft.rfft(np.hanning(n) * y, nfft))
    step = rate / nfft
    low, high = math.ceil(max(BAND[0], 2.0 / length) / step), math.floor(top / step)
    if high < low:
        return None
    j = low + int(np.argmax(spectrum[low:high + 1]))
    offset = 0.0
    if 0 < j < len(spectrum) - 1 and np.all(spectrum[j - 1:j + 2] > 0):
        a, b, c = np.log(spectrum[j - 1:j + 2])
        curvature = a - 2.0 * b + c
        if curvature < 0:  # a maximum: the parabola's vertex, within half a bin
            offset = float(np.clip(0.5 * (a - c) / curvature, -0.5, 0.5))
    frequency = float(np.clip((j + offset) * step, low * step, high * step))
    return frequency, envelope(y, frequency / rate)


def envelope(y: np.ndarray, cycles: float) -> np.ndarray:
    """The amplitude of the sinusoid of ``cycles`` per sample fitted to ``y`` by least
    squares over every window of one period (rounded up to whole samples) inside it: exact
    for a sinusoid of that frequency, whatever the samples per period."""
    n = len(y)
    span = math.ceil(1.0 / cycles - 1e-9)
    phase = 2.0 * np.pi * cycles * np.arange(n)
    c, s = np.cos(phase), np.sin(phase)

    def window(x: np.ndarray) -> np.ndarray:  # the sum over each window of ``span`` samples
        summed = np.concatenate(([0.0], np.cumsum(x)))
        return summed[span:] - summed[:-span]

    cc, ss, cs = window(c * c), window(s * s), window(c * s)
    yc, ys = window(y * c), window(y * s)
    det = cc * ss - cs * cs
    return np.hypot(yc * ss - ys * cs, ys * cc - yc * cs) / det
