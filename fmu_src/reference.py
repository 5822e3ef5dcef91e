"""Sinusoidal reference trajectories with their first and second derivatives."""
from __future__ import annotations

import math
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

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(r rad, r' rad/s, r'' rad/s^2) at time ``t`` (s)."""
        omega = 2.0 * math.pi * self.frequency
        angle = omega * t + self.phase
        s = self.amplitude * math.sin(angle)
        return self.offset + s, self.amplitude * omega * math.cos(angle), -omega * omega * s
