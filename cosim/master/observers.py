"""Observers: they watch a run; they never change it. (The steps themselves are recorded
by :mod:`cosim.master.recording`.)

:class:`Progress` drives a progress bar; :class:`TimingRecorder` records a device's timing
after every step (:mod:`cosim.hil.device`).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from cosim.exceptions import FMUError
from cosim.hil.device import COUNTERS, TIMING_LOCALS

from .slave import Slave, real_array, vr_array


class Progress:
    """A tqdm bar updated every ``every`` steps (off when ``enabled`` is false)."""

    def __init__(self, steps: int, label: str, enabled: bool = True, every: int = 250) -> None:
        self.every = every
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=steps, desc=label, unit="step", leave=False, mininterval=0.2)

    def __call__(self, k: int, t: float) -> None:
        # Called after every step (Python loop) or after every chunk (native loop).
        if self.bar is not None and k + 1 - self.bar.n >= self.every:
            self.bar.update(k + 1 - self.bar.n)

    def close(self) -> None:
        """Remove the bar."""
        if self.bar is not None:
            self.bar.close()


class TimingRecorder:
    """Observer: the HIL slave's lateness and round trip after every step.

    Each is kept as counts in bins with its exact maximum, so memory does not grow with the
    run: bins of :data:`FINE` up to :data:`FINE_RANGE`, of :data:`COARSE` from there up to
    :data:`RANGE`, one overflow bin above. The median and 99th percentile are the upper
    edge of their bin (at most the maximum; a percentile in the overflow bin is the
    maximum): within 1 us below 10 ms, within 0.1 ms above.
    """

    FINE, FINE_RANGE = 1e-6, 0.01
    """s: the width of the fine bins and where they end."""
    COARSE, RANGE = 1e-4, 0.1
    """s: the width of the coarse bins and where they end."""

    def __init__(self, slave: Slave) -> None:
        self.slave = slave
        self.vrs = vr_array([slave.variables[n].value_reference for n in TIMING_LOCALS])
        self.values = real_array([0.0] * len(TIMING_LOCALS))
        self._fine = int(round(self.FINE_RANGE / self.FINE))
        self._bins = self._fine + int(round((self.RANGE - self.FINE_RANGE) / self.COARSE))
        self.counts = np.zeros((len(TIMING_LOCALS), self._bins + 1), dtype=np.int64)
        self.maxima = [-math.inf] * len(TIMING_LOCALS)
        self.steps_done = 0

    def _bin(self, value: float) -> int:
        if value < self.FINE_RANGE:
            return max(int(value / self.FINE), 0)
        return min(self._fine + int((value - self.FINE_RANGE) / self.COARSE), self._bins)

    def _upper_edge(self, index: int) -> float:
        if index < self._fine:
            return (index + 1) * self.FINE
        return self.FINE_RANGE + (index - self._fine + 1) * self.COARSE

    def __call__(self, k: int, t: float) -> None:
        self.slave.get_reals(self.vrs, self.values)
        for i, value in enumerate(self.values):
            if math.isfinite(value):
                self.counts[i, self._bin(value)] += 1
                if value > self.maxima[i]:
                    self.maxima[i] = value
        self.steps_done = k + 1

    def _percentile(self, cumulative: np.ndarray, i: int, share: float) -> float:
        index = int(np.searchsorted(cumulative, share * cumulative[-1]))
        if index >= self._bins:
            return self.maxima[i]
        return min(self._upper_edge(index), self.maxima[i])

    def report(self, step: float) -> dict[str, Any]:
        """The HIL report: lateness and round-trip statistics and the slave's counters."""
        report: dict[str, Any] = {"steps": self.steps_done, "step_s": step}
        for i, name in enumerate(TIMING_LOCALS):
            cumulative = np.cumsum(self.counts[i])
            report[name] = ({"median_s": self._percentile(cumulative, i, 0.5),
                             "p99_s": self._percentile(cumulative, i, 0.99),
                             "max_s": float(self.maxima[i])} if cumulative[-1] else None)
        try:
            report.update(self.slave.get_values(list(COUNTERS)))
        except FMUError as exc:
            report["counters_error"] = str(exc)
        return report
