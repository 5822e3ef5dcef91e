"""Wall-clock pacing against an absolute schedule: deadline k is start + k * period, so
errors never accumulate (a late step is followed by a shorter wait, not a shifted grid)."""
from __future__ import annotations

import time

SPIN = 0.0002
"""s before a deadline at which sleeping stops and the wait spins: ``time.sleep`` overshoots
by tens of microseconds, which is a noticeable share of a 1-2 ms period."""


class Schedule:
    """Deadlines ``start + k * period`` on :func:`time.perf_counter`.

    Parameters
    ----------
    period : float
        Wall-clock period, s (the communication step divided by the real-time factor).
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.start = time.perf_counter()

    def restart(self) -> None:
        """Count deadlines from now."""
        self.start = time.perf_counter()

    def wait(self, k: int) -> tuple[float, float]:
        """Wait for deadline ``k``; return (arrival, lateness), s.

        ``arrival`` is how late the call came (> 0: the deadline had passed before the wait
        began, a missed deadline); ``lateness`` is how late the wait returned.
        """
        deadline = self.start + k * self.period
        now = time.perf_counter()
        arrival = now - deadline
        if arrival < -SPIN:
            time.sleep(-arrival - SPIN)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        return arrival, now - deadline
