"""The points a run's plots draw, kept as the run goes: :class:`PlotPoints`, a sink of
:mod:`cosim.master.recording` whose memory does not grow with the run's length."""
from __future__ import annotations

import math

import numpy as np

from cosim.master.recording import Layout

AXES = (("theta", "Pitch", "rad"), ("psi", "Yaw", "rad"))
"""(variable, label, unit) of the two axes the plots show."""
LYAPUNOV = ("lyapunov_V", "lyapunov_V_dot", "reaching_rate")
"""The IPBSMC FMU's Lyapunov diagnostics, kept when a run records them."""
MAX_POINTS = 4000
"""Most points a plotted line gets (two more for the last, partial bin): a longer run is
shown by the smallest and largest value
of each run of samples (the envelope, chattering included), a shorter one sample by sample."""
SENSING_WINDOW = (0.0, 2.0)
"""s: the span of sensing.png, kept sample by sample (the transient, where the estimator
works hardest)."""


class PlotPoints:
    """Sink (:mod:`cosim.master.recording`): the points the plots of a run draw, kept as
    the run goes, at most :data:`MAX_POINTS` per line whatever the run's length."""

    def __init__(self) -> None:
        # Per line: preallocated (times, values) and how many are filled (a list of small
        # arrays per chunk would cost more in headers than the points themselves).
        self.lines: dict[str, list] = {}
        self.window: dict[str, list[np.ndarray]] = {}
        self._every = 1
        self._capacity = 0
        self._pending: dict[str, np.ndarray] = {}
        self.has_truth = False

    def start(self, layout: Layout) -> None:
        names = set(layout.names)
        self.has_truth = all(f"{a}_true" in names for a, _, _ in AXES)
        self._every = max(1, math.ceil(2 * layout.steps / MAX_POINTS)) \
            if layout.steps > MAX_POINTS else 1
        self._capacity = layout.steps if self._every == 1 else 2 * (layout.steps // self._every + 1)

    def _derived(self, chunk: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        lines = {}
        for axis, _, _ in AXES:
            true = chunk.get(f"{axis}_true", chunk[axis])
            lines[f"{axis}_ref"] = chunk[f"{axis}_ref"]
            lines[f"{axis}_shown"] = true
            lines[f"e_{axis}"] = true - chunk[f"{axis}_ref"]
        for name in ("Vp", "Vy", "dVp", "dVy", *LYAPUNOV):
            if name in chunk:
                lines[name] = chunk[name]
        return lines

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        t = chunk["time"]
        if self.has_truth and t[0] <= SENSING_WINDOW[1]:
            shown = (t >= SENSING_WINDOW[0]) & (t <= SENSING_WINDOW[1])
            for name in ("time", *(f"{a}{x}" for a, _, _ in AXES
                                   for x in ("", "_true", "_dot", "_dot_true"))):
                if name in chunk:
                    self.window.setdefault(name, []).append(chunk[name][shown])
        lines = {"time": t, **self._derived(chunk)}
        joined = {n: np.concatenate((self._pending[n], v)) if n in self._pending else v
                  for n, v in lines.items()}
        full = len(joined["time"]) // self._every * self._every
        self._pending = {n: v[full:] for n, v in joined.items()}
        if full:
            self._keep({n: v[:full] for n, v in joined.items()})

    def close(self, status: str) -> None:
        if self._pending and len(self._pending["time"]):
            every, self._every = self._every, len(self._pending["time"])
            self._keep(self._pending)
            self._every = every
        self._pending = {}

    def _keep(self, lines: dict[str, np.ndarray]) -> None:
        t = lines["time"]
        for name, v in lines.items():
            if name == "time":
                continue
            if self._every == 1:
                times, values = t, v
            else:  # each bin's smallest and largest value, in the order they came
                bins_t = t.reshape(-1, self._every)
                bins_v = v.reshape(-1, self._every)
                low, high = np.nanargmin(_finite_or_nan(bins_v), 1), np.nanargmax(_finite_or_nan(bins_v), 1)
                order = np.sort(np.stack([low, high], 1), 1)
                rows = np.arange(len(bins_t))[:, None]
                times, values = bins_t[rows, order].ravel(), bins_v[rows, order].ravel()
            kept = self.lines.get(name)
            if kept is None:
                kept = self.lines[name] = [np.empty(self._capacity), np.empty(self._capacity), 0]
            filled = kept[2] + len(times)
            if filled > len(kept[0]):  # more steps than the layout said: grow
                size = max(filled, 2 * len(kept[0]))
                kept[0], kept[1] = (np.resize(kept[0], size), np.resize(kept[1], size))
            kept[0][kept[2]:filled], kept[1][kept[2]:filled] = times, values
            kept[2] = filled

    def line(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(t, values) of a kept line."""
        times, values, filled = self.lines.get(name, (np.zeros(0), np.zeros(0), 0))
        return times[:filled], values[:filled]

    def sensing(self) -> dict[str, np.ndarray]:
        """The sensing columns over :data:`SENSING_WINDOW`, sample by sample."""
        return {n: np.concatenate(parts) for n, parts in self.window.items()}


def _finite_or_nan(values: np.ndarray) -> np.ndarray:
    # A bin of nothing but nan keeps nan; nanargmin would raise on it.
    out = np.where(np.isfinite(values), values, np.nan)
    empty = np.all(np.isnan(out), axis=1)
    out[empty, 0] = 0.0
    return out
