"""Transport delays of a real unit: the motor voltages reach the rotors late, the encoder
readings reach the controller late (USB transfers, the amplifier, the board's filters).

Each delay keeps the history it needs as a flat tuple of floats (:attr:`history`), which an
FMU saves in its state. Delays of any length are exact, not only whole samples: the command
a rotor gets over a communication step is piecewise constant, and
:meth:`CommandDelay.segments` says where it changes; the delayed angles are interpolated
linearly between the communication points (exact at them, so a delay of N samples is the
undelayed signal shifted by N samples).

Before the first command the rotors get 0 V (the motors were off); before the first sample
the angles are the first state moved back along its initial rates (the unit was already in
that motion, as :mod:`fmu_src.sensing` assumes of the rate channels).
"""
from __future__ import annotations

EDGE = 1e-9
"""Relative to the step: a change of command closer than this to a step's end is at it
(the master's t0 + k h and a delay of N h differ from k' h by rounding)."""


class CommandDelay:
    """The motor voltages after a transport delay of ``delay`` seconds (0: none)."""

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self.history: tuple[float, ...] = ()
        """(t s, Vp V, Vy V) of every command still needed, oldest first: each holds from
        its t until the next one's."""

    def reset(self) -> None:
        """Forget every command (a new run starts)."""
        self.history = ()

    def segments(self, t: float, h: float, Vp: float, Vy: float) -> list[tuple[float, float, float]]:
        """Send ``(Vp, Vy)`` at ``t`` (held until the next send) and return what the rotors
        get over [t, t + h]: (duration s, Vp V, Vy V) pieces, in time order, summing to h."""
        if self.delay <= 0.0:
            return [(h, Vp, Vy)]
        commands = self.history + (t, Vp, Vy)
        start, end, eps = t - self.delay, t + h - self.delay, EDGE * h
        # Offsets from the step's start, so that an unbroken step lasts exactly h.
        pieces, done = [], 0.0
        held = (0.0, 0.0)  # before the first command
        keep = 0  # the oldest command still needed from the next step on
        for i in range(0, len(commands), 3):
            sent = commands[i]
            if sent <= start + eps:
                held, keep = (commands[i + 1], commands[i + 2]), i
                continue
            if sent >= end - eps:
                break
            pieces.append((sent - start - done, *held))
            held, done = (commands[i + 1], commands[i + 2]), sent - start
        pieces.append((h - done, *held))
        # From the next step on, the command in force at its delayed start (this end) and
        # every later one are needed.
        for i in range(keep, len(commands), 3):
            if commands[i] <= end + eps:
                keep = i
        self.history = commands[keep:]
        return pieces


class MeasurementDelay:
    """The plant's angles and rates as the sensors get them, ``delay`` seconds late."""

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self.history: tuple[float, ...] = ()
        """(t s, theta rad, psi rad, theta_dot rad/s, psi_dot rad/s) of the samples still
        needed, oldest first."""

    def reset(self) -> None:
        """Forget every sample (a new run starts)."""
        self.history = ()

    def delayed(self, state: tuple[float, ...], t: float) -> tuple[float, float, float, float]:
        """Record ``state`` (its first four values) at ``t`` (s; in time order) and return
        (theta, psi, theta_dot, psi_dot) at ``t - delay``."""
        now = (t, state[0], state[1], state[2], state[3])
        if self.delay <= 0.0:
            return now[1:]
        if not self.history:  # before the run: the initial motion, moved back
            self.history = now
        samples = self.history + now if self.history[-5] < t else self.history[:-5] + now
        wanted = t - self.delay
        if wanted <= samples[0]:
            t0, q0, r0 = samples[0], samples[1:3], samples[3:5]
            back = t0 - wanted
            self.history = samples
            return q0[0] - r0[0] * back, q0[1] - r0[1] * back, r0[0], r0[1]
        i = 0
        while samples[i + 5] < wanted:  # the sample pair around the wanted time
            i += 5
        t_a, t_b = samples[i], samples[i + 5]
        self.history = samples[i:]
        a, b = samples[i + 1:i + 5], samples[i + 6:i + 10]
        share = (wanted - t_a) / (t_b - t_a) if t_b > t_a else 1.0
        if share <= EDGE or share >= 1.0 - EDGE:  # on a sample: that sample, exactly
            return a if share <= EDGE else b
        return tuple(x + share * (y - x) for x, y in zip(a, b))
