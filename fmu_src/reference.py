"""Sinusoidal reference trajectories with their first and second derivatives."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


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
