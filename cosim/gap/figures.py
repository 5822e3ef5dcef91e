"""The figures the paper reports of its hardware runs, read from a run's metrics, on the
encoder angle (what the paper measured, the ``<axis>_measured`` metric groups) and on the
true angle; a configuration's figures over its encoder phases; and which of them a term
changes.

Names: ``encoder.<axis>.<figure>`` and ``true.<axis>.<figure>`` for axis ``theta``, ``psi``
and figure

- ``steady_4s``: max |e| from 4 s (the paper's "within 4 s"; ``steady_state_band_4s``),
- ``steady``: max |e| from the scenario's ``steady_state_from`` (10 s in the lab scenarios),
- ``max_error``: the whole run's max |e|, the transient's,
- ``settling``: the settling time into 0.1 rad (``settling_time_100mrad``), s;

and ``Vp.peak``, ``Vy.peak`` (V), ``V.peak`` (the larger), ``Vp.saturated``,
``Vy.saturated`` (the run's share of steps at the limit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXES = ("theta", "psi")
MOTORS = ("Vp", "Vy")
SOURCES = {"encoder": "{axis}_measured", "true": "{axis}"}
"""Where each source's figures are: the metric group of the axis."""
ANGLE_FIGURES = {"steady_4s": "steady_state_band_4s", "steady": "steady_state_band",
                 "max_error": "max_abs_error", "settling": "settling_time_100mrad"}
VOLTAGE_FIGURES = {"peak": "peak_abs", "saturated": "saturated_fraction"}
FIGURE_NAMES = tuple([f"{source}.{axis}.{figure}" for source in SOURCES for axis in AXES
                      for figure in ANGLE_FIGURES]
                     + [f"{motor}.{figure}" for motor in MOTORS for figure in VOLTAGE_FIGURES]
                     + ["V.peak"])


def figures_of(metrics: dict[str, float] | None, duration: float) -> dict[str, float]:
    """The figures of one run from its flat metrics (``theta_measured.max_abs_error``...;
    None for a failed run: every figure nan). A settling time that never came (the run ended
    outside 0.1 rad) is the run's ``duration`` (s): it settled later than that, if ever."""
    if metrics is None:
        return dict.fromkeys(FIGURE_NAMES, math.nan)
    out = {}
    for source, group in SOURCES.items():
        for axis in AXES:
            for figure, metric in ANGLE_FIGURES.items():
                value = metrics[f"{group.format(axis=axis)}.{metric}"]
                if figure == "settling" and math.isnan(value):
                    value = duration
                out[f"{source}.{axis}.{figure}"] = value
    for motor in MOTORS:
        for figure, metric in VOLTAGE_FIGURES.items():
            out[f"{motor}.{figure}"] = metrics[f"{motor}.{metric}"]
    peaks = out["Vp.peak"], out["Vy.peak"]
    out["V.peak"] = math.nan if math.isnan(sum(peaks)) else max(peaks)
    return out


def resolution(counts: tuple[int, int], step: float, steps: int) -> dict[str, float]:
    """The smallest change each figure can show: one encoder count (rad, ``counts`` per
    revolution of pitch and yaw; 0 for exact angles) for an angle, one step (s) for a
    settling time, one step's share for a saturated share, 0 for a peak voltage."""
    count = {axis: 2 * math.pi / c if c else 0.0 for axis, c in zip(AXES, counts)}
    out = {}
    for name in FIGURE_NAMES:
        parts = name.split(".")
        if parts[-1] == "settling":
            out[name] = step
        elif parts[-1] == "saturated":
            out[name] = 1.0 / steps
        elif parts[-1] == "peak":
            out[name] = 0.0
        else:
            out[name] = count[parts[1]]
    return out


@dataclass(frozen=True)
class Figures:
    """A configuration's figures over its runs (one per encoder phase): the mean, and the
    least and largest value. A figure that is nan in any run (a failed run, a run that never
    settled) is nan."""

    mean: dict[str, float]
    low: dict[str, float]
    high: dict[str, float]
    runs: int

    @classmethod
    def of(cls, runs: list[dict[str, float]]) -> "Figures":
        """The figures of the runs of one configuration (each from :func:`figures_of`)."""
        if not runs:
            nan = dict.fromkeys(FIGURE_NAMES, math.nan)
            return cls(nan, nan, nan, 0)
        table = {name: np.array([run[name] for run in runs], dtype=float) for name in FIGURE_NAMES}
        return cls({n: float(np.mean(v)) for n, v in table.items()},
                   {n: float(np.min(v)) for n, v in table.items()},
                   {n: float(np.max(v)) for n, v in table.items()}, len(runs))


def contributions(term: Figures, twin: Figures, floor: dict[str, float]) -> dict[str, float | None]:
    """Each figure's change from the twin (term mean - twin mean), or None where the term
    makes none we can tell: the change is within the figure's resolution (``floor``), or the
    term's values over the encoder phases overlap the twin's (a spread that a change no lab
    can see, the encoder's zero within one count, makes as well). A nan on one side only is
    a contribution (nan)."""
    out: dict[str, float | None] = {}
    for name in FIGURE_NAMES:
        a, b = term.mean[name], twin.mean[name]
        if math.isnan(a) or math.isnan(b):
            out[name] = None if math.isnan(a) and math.isnan(b) else math.nan
            continue
        overlap = term.runs > 1 and twin.runs > 1 and (term.low[name] <= twin.high[name]
                                                        and twin.low[name] <= term.high[name])
        out[name] = None if abs(a - b) <= floor[name] or overlap else a - b
    return out
