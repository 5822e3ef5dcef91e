"""Reference trajectories with their first and second derivatives.

:class:`Sinusoid` is one sinusoid plus an offset (what the controllers' internal reference
can express); :class:`Reference` is an offset plus sums of sinusoids, of prefiltered steps
(:class:`Step`) and of prefiltered ramps (:class:`Ramp`). Both give ``evaluate(t) -> (r, r',
r'')`` and ``evaluate_many(times) -> ([r], [r'], [r''])``, the latter with the bits of the
former at every time.
"""
from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import islice
from operator import le

SETTLED = 50.0
"""w tau from which a step or a ramp counts as settled: a step then adds exactly its size to
r and nothing to r', r''; a ramp k (tau - 2/w) to r, k to r' and nothing to r'' (the terms
left out are below 51 exp(-50) < 1e-20 of D w and k w; r and r' have the bits of the full
formulas there)."""


@dataclass(frozen=True)
class Sinusoid:
    """``offset + amplitude * sin(2*pi*frequency*t + phase)``.

    Attributes
    ----------
    amplitude : float
        rad.
    frequency : float
        Hz.
    phase : float
        rad.
    offset : float
        rad.
    """

    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0
    offset: float = 0.0

    def _factors(self) -> tuple[float, float, float]:
        # omega rad/s, and the factors of cos and sin in r' and r'' (the same products, in
        # the same order, for one time and for many: the same bits).
        omega = 2.0 * math.pi * self.frequency
        return omega, self.amplitude * omega, -omega * omega

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(r rad, r' rad/s, r'' rad/s^2) at time ``t`` (s)."""
        omega, rate, curvature = self._factors()
        angle = omega * t + self.phase
        s = self.amplitude * math.sin(angle)
        return self.offset + s, rate * math.cos(angle), curvature * s

    def evaluate_many(self, times: Sequence[float]) -> tuple[list[float], list[float], list[float]]:
        """:meth:`evaluate` at each of ``times`` (s), as the lists (r, r', r'')."""
        omega, rate, curvature = self._factors()
        amplitude, phase, offset = self.amplitude, self.phase, self.offset
        angles = [omega * t + phase for t in times]
        sines = [amplitude * math.sin(angle) for angle in angles]
        return ([offset + s for s in sines], [rate * math.cos(angle) for angle in angles],
                [curvature * s for s in sines])


@dataclass(frozen=True)
class Step:
    """A step of ``size`` (rad) at ``time`` (s), seen through the reference's prefilter."""

    time: float
    size: float


@dataclass(frozen=True)
class Ramp:
    """A ramp of ``slope`` (rad/s) from ``time`` (s), seen through the reference's prefilter."""

    time: float
    slope: float


@dataclass(frozen=True)
class Reference:
    """``offset`` + sum of sinusoids + sum of prefiltered steps + sum of prefiltered ramps.

    With w = ``prefilter_omega`` (rad/s) and tau = t - t0 (s), every step and ramp contributes
    nothing before its time t0 (tau < 0) and from tau = 0 on:

    * a step of size D (rad), through the critically damped second-order prefilter
      w^2 / (s + w)^2 (unit gain)::

          r   = D (1 - (1 + w tau) exp(-w tau))
          r'  = D w^2 tau exp(-w tau)              (peak D w / e at tau = 1/w)
          r'' = D w^2 (1 - w tau) exp(-w tau)      (peak D w^2 at tau = 0)

      r is continuous with r' = 0 at t0; r'' jumps from 0 to D w^2 there (bounded).

    * a ramp of slope k (rad/s), the integral of a prefiltered step of k in the rate::

          r   = k (tau - (2 - (2 + w tau) exp(-w tau)) / w)
          r'  = k (1 - (1 + w tau) exp(-w tau))
          r'' = k w^2 tau exp(-w tau)

      r and r' are continuous with 0 at t0, r'' too; r tends to k (tau - 2/w) (a lag 2/w).

    * a sinusoid (:class:`Sinusoid`) ``amplitude * sin(2 pi frequency t + phase)`` with
      r' and r'' as in :meth:`Sinusoid.evaluate`; its own ``offset`` adds to ``offset``.

    From w tau >= :data:`SETTLED` (= 50) on, the exp(-w tau) terms of r' and r'' are
    dropped (below 1e-20 of D w, k w), which lets ``evaluate_many`` skip settled samples.

    Each of r, r', r'' is summed left to right: offset, the sinusoids, the steps, the ramps
    in their order (r' and r'' start from -0.0, the exact identity of addition). A reference
    of one sinusoid thus has the bits of that :class:`Sinusoid`; a derivative no component
    contributes to is -0.0. ``evaluate_many`` gives the bits of ``evaluate``.

    Attributes
    ----------
    offset : float
        rad.
    sinusoids : tuple of Sinusoid
    steps : tuple of Step
    ramps : tuple of Ramp
    prefilter_omega : float or None
        Natural frequency of the steps' and ramps' prefilter, rad/s (> 0, finite); required
        when there is a step or a ramp.
    """

    offset: float = 0.0
    sinusoids: tuple[Sinusoid, ...] = ()
    steps: tuple[Step, ...] = ()
    ramps: tuple[Ramp, ...] = ()
    prefilter_omega: float | None = None

    def __post_init__(self) -> None:
        for name in ("sinusoids", "steps", "ramps"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        w = self.prefilter_omega
        if (self.steps or self.ramps) and w is None:
            raise ValueError("a Reference with steps or ramps needs prefilter_omega (rad/s)")
        if w is not None and not (math.isfinite(w) and w > 0):
            raise ValueError(f"prefilter_omega must be finite and > 0 (rad/s), got {w!r}")

    def as_sinusoid(self) -> Sinusoid | None:
        """The same reference as one :class:`Sinusoid` (the same bits, but for the sign of a
        zero derivative), or None when it has steps, ramps or more than one sinusoid."""
        if self.steps or self.ramps or len(self.sinusoids) > 1:
            return None
        if not self.sinusoids:
            return Sinusoid(offset=self.offset)
        wave = self.sinusoids[0]
        return Sinusoid(wave.amplitude, wave.frequency, wave.phase, self._base())

    def _base(self) -> float:
        base = self.offset
        for wave in self.sinusoids:
            if wave.offset:
                base += wave.offset
        return base

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(r rad, r' rad/s, r'' rad/s^2) at time ``t`` (s)."""
        r, r_dot, r_ddot = self._base(), -0.0, -0.0
        for wave in self.sinusoids:
            omega, rate, curvature = wave._factors()
            angle = omega * t + wave.phase
            s = wave.amplitude * math.sin(angle)
            r += s
            r_dot += rate * math.cos(angle)
            r_ddot += curvature * s
        if self.steps or self.ramps:
            w = self.prefilter_omega
            w2 = w * w
            for step in self.steps:
                tau = t - step.time
                if tau >= 0.0:
                    x = w * tau
                    if x >= SETTLED:
                        r += step.size
                        continue
                    e = math.exp(-x)
                    size, gain = step.size, step.size * w2
                    r += size * (1.0 - (1.0 + x) * e)
                    r_dot += gain * tau * e
                    r_ddot += gain * (1.0 - x) * e
            for ramp in self.ramps:
                tau = t - ramp.time
                if tau >= 0.0:
                    x = w * tau
                    slope = ramp.slope
                    if x >= SETTLED:
                        r += slope * (tau - 2.0 / w)
                        r_dot += slope
                        continue
                    e = math.exp(-x)
                    r += slope * (tau - (2.0 - (2.0 + x) * e) / w)
                    r_dot += slope * (1.0 - (1.0 + x) * e)
                    r_ddot += slope * w2 * tau * e
        return r, r_dot, r_ddot

    def evaluate_many(self, times: Sequence[float]) -> tuple[list[float], list[float], list[float]]:
        """:meth:`evaluate` at each of ``times`` (s), as the lists (r, r', r'').

        Component by component over all times (the same operations in the same order as
        :meth:`evaluate`, so the same bits); with times in increasing order, a step or a
        ramp is computed only from its time on.
        """
        times = list(times)
        n = len(times)
        r, r_dot, r_ddot = [self._base()] * n, [-0.0] * n, [-0.0] * n
        sin, cos, exp = math.sin, math.cos, math.exp
        for wave in self.sinusoids:
            omega, rate, curvature = wave._factors()
            amplitude, phase = wave.amplitude, wave.phase
            angles = [omega * t + phase for t in times]
            sines = [amplitude * sin(angle) for angle in angles]
            r = [a + s for a, s in zip(r, sines)]
            r_dot = [a + rate * cos(angle) for a, angle in zip(r_dot, angles)]
            r_ddot = [a + curvature * s for a, s in zip(r_ddot, sines)]
        if not (self.steps or self.ramps):
            return r, r_dot, r_ddot
        w = self.prefilter_omega
        w2 = w * w
        increasing = all(map(le, times, islice(times, 1, None)))
        two_over_w = 2.0 / w
        for step in self.steps:
            t0, size, gain = step.time, step.size, step.size * w2
            start, settled = _window(times, t0, w, increasing)
            for k in range(start, settled):
                tau = times[k] - t0
                if tau >= 0.0:
                    x = w * tau
                    if x >= SETTLED:
                        r[k] += size
                        continue
                    e = exp(-x)
                    r[k] += size * (1.0 - (1.0 + x) * e)
                    r_dot[k] += gain * tau * e
                    r_ddot[k] += gain * (1.0 - x) * e
            r[settled:] = [a + size for a in islice(r, settled, None)]
        for ramp in self.ramps:
            t0, slope = ramp.time, ramp.slope
            start, settled = _window(times, t0, w, increasing)
            for k in range(start, settled):
                tau = times[k] - t0
                if tau >= 0.0:
                    x = w * tau
                    if x >= SETTLED:
                        r[k] += slope * (tau - two_over_w)
                        r_dot[k] += slope
                        continue
                    e = exp(-x)
                    r[k] += slope * (tau - (2.0 - (2.0 + x) * e) / w)
                    r_dot[k] += slope * (1.0 - (1.0 + x) * e)
                    r_ddot[k] += slope * w2 * tau * e
            r[settled:] = [a + slope * ((t - t0) - two_over_w)
                           for a, t in zip(islice(r, settled, None), islice(times, settled, None))]
            r_dot[settled:] = [a + slope for a in islice(r_dot, settled, None)]
        return r, r_dot, r_ddot


def _window(times: list[float], t0: float, w: float, increasing: bool) -> tuple[int, int]:
    """Indices [start, settled) of ``times`` where a step or ramp at ``t0`` is neither zero
    (before t0) nor settled (w (t - t0) >= SETTLED): all of them unless ``increasing``.
    Both bounds test the same expressions as the loop, which are monotone in t."""
    if not increasing:
        return 0, len(times)
    start = bisect_left(times, 0.0, key=lambda t: t - t0)
    return start, bisect_left(times, SETTLED, lo=start, key=lambda t: w * (t - t0))
