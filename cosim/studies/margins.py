"""Robustness margins: which runs of a study meet the paper's bounds, and, per controller,
the largest mismatch of each swept parameter it tolerates.

A run **passes** when it completed, the steady-state error of both true angles (max |e| from
the scenario's ``steady_state_from``, ``theta.steady_state_band`` / ``psi.steady_state_band``)
is at most ``bound``, neither motor spent more than ``max_saturated_fraction`` of that same
steady window at the ±V_max limit (``Vp.saturated_fraction_steady``: "within ±24 V", a law
that rides the limit is not the law; the start-up transient does not count, and the share
does not depend on the run's length), and neither angle oscillates in that window beyond
``max_oscillation`` (``theta.oscillation_amplitude``, :mod:`cosim.report.oscillation`: a
limit cycle fails whatever its error bound says).

The **margin** of a parameter is read on the line of the grid through the nominal point
(every other axis at its nominal value): from the nominal value, outwards in each direction,
the last value before the first failing one. A margin at the end of the sweep is a lower
bound on the true one (``at_edge``); a controller that fails at the nominal point has no
margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from cosim.exceptions import ConfigError
from cosim.report.oscillation import MAX_OSCILLATION
from cosim.tomlfile import Fields

BOUND_METRICS = ("theta.steady_state_band", "psi.steady_state_band")
SATURATION_METRICS = ("Vp.saturated_fraction_steady", "Vy.saturated_fraction_steady")
OSCILLATION_METRICS = ("theta.oscillation_amplitude", "psi.oscillation_amplitude")


@dataclass(frozen=True)
class MarginCriteria:
    """The ``[margins]`` table of a study file.

    Attributes
    ----------
    bound : float
        rad: the largest steady-state |e| of either true angle a passing run may have (the
        paper's 0.05 undisturbed, 0.08 disturbed).
    max_saturated_fraction : float
        The largest fraction of the steady window either motor may spend at the voltage
        limit (default 0: a single sample at the limit fails the run).
    max_oscillation : float
        rad: the largest sustained oscillation either true angle may have in the steady
        window (default :data:`MAX_OSCILLATION`).
    """

    bound: float
    max_saturated_fraction: float
    max_oscillation: float = MAX_OSCILLATION

    def verdict(self, status: str, metrics: dict[str, float]) -> str:
        """The first that applies of ``failed`` (the run did not complete, or a metric is
        nan), ``saturated`` (a motor at the limit too long), ``oscillating`` (an angle on a
        limit cycle beyond ``max_oscillation``), ``over_bound`` (a steady error over
        ``bound``); else ``pass``."""
        errors = [metrics.get(name, math.nan) for name in BOUND_METRICS]
        saturated = [metrics.get(name, math.nan) for name in SATURATION_METRICS]
        oscillations = [metrics.get(name, math.nan) for name in OSCILLATION_METRICS]
        if status != "complete" or not all(math.isfinite(v)
                                           for v in errors + saturated + oscillations):
            return "failed"
        if any(s > self.max_saturated_fraction for s in saturated):
            return "saturated"
        if any(a > self.max_oscillation for a in oscillations):
            return "oscillating"
        return "over_bound" if any(e > self.bound for e in errors) else "pass"

    def passes(self, status: str, metrics: dict[str, float]) -> bool:
        """Whether a run of ``status`` with these flat metrics meets the bounds."""
        return self.verdict(status, metrics) == "pass"


def read_criteria(f: Fields) -> MarginCriteria | None:
    """The study file's ``[margins]`` table (None without one)."""
    if "margins" not in f.data:
        return None
    sub = f.table("margins")
    bound = sub.positive("bound")
    saturated = sub.get("max_saturated_fraction", float, 0.0)
    oscillation = sub.get("max_oscillation", float, MAX_OSCILLATION)
    sub.done()
    if not 0.0 <= saturated <= 1.0:
        raise ConfigError(f"{f.source}: field 'margins.max_saturated_fraction' must be from 0 "
                          f"to 1, got {saturated}")
    if not 0.0 <= oscillation < math.inf:
        raise ConfigError(f"{f.source}: field 'margins.max_oscillation' must be finite and "
                          f">= 0 (rad), got {oscillation}")
    return MarginCriteria(bound, saturated, oscillation)


class IncompleteSweep(ValueError):
    """Runs of the line through the nominal point are missing (an interrupted study)."""


@dataclass(frozen=True)
class Margin:
    """The range of one parameter a controller tolerates around its nominal value.

    ``low``/``high`` are the furthest passing values contiguous with the nominal one (None:
    the nominal point itself fails); ``low_at_edge``/``high_at_edge``: that value is the
    end of the sweep, so the true margin is at least as wide.
    """

    parameter: str
    nominal: float
    low: float | None
    high: float | None
    low_at_edge: bool
    high_at_edge: bool


def margin_along(parameter: str, values: Sequence[float], nominal: float,
                 passed: Sequence[bool]) -> Margin:
    """The margin on a line of a sweep: ``values`` (any order) with ``passed`` for each, one
    of them the ``nominal`` value."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    xs = [float(values[i]) for i in order]
    ok = [bool(passed[i]) for i in order]
    centre = min(range(len(xs)), key=lambda i: abs(xs[i] - nominal))
    if not math.isclose(xs[centre], nominal, rel_tol=1e-9, abs_tol=1e-15):
        raise ValueError(f"{parameter}: the sweep has no run at the nominal value {nominal}")
    if not ok[centre]:
        return Margin(parameter, nominal, None, None, False, False)
    lo = centre
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = centre
    while hi < len(xs) - 1 and ok[hi + 1]:
        hi += 1
    return Margin(parameter, nominal, xs[lo], xs[hi], lo == 0, hi == len(xs) - 1)


def grid_margins(axes: Sequence[tuple[str, Sequence[float]]], nominal: dict[str, float],
                 rows: Sequence[tuple[dict[str, float], bool]]) -> list[Margin]:
    """The margin of each grid axis, on the line through the nominal point.

    ``axes``: (name, absolute values) per axis; ``rows``: (the run's parameter values,
    passed) per run.
    """
    margins = []
    for name, values in axes:
        others = [n for n, _ in axes if n != name]
        line = {}
        for params, passed in rows:
            if all(math.isclose(params[o], nominal[o], rel_tol=1e-9, abs_tol=1e-15) for o in others):
                line[float(params[name])] = passed
        missing = [v for v in values if float(v) not in line]
        if missing:
            raise IncompleteSweep(f"{name}: no run at {missing[0]} on the line through the "
                                  f"nominal point")
        margins.append(margin_along(name, list(line), nominal[name], list(line.values())))
    return margins


def check_axes_hold_nominal(source: Any, axes: Sequence[tuple[str, Sequence[float]]],
                            nominal: dict[str, float]) -> None:
    """A margin is read from the nominal point: each axis must hold its nominal value."""
    for name, values in axes:
        if not any(math.isclose(float(v), nominal[name], rel_tol=1e-9, abs_tol=1e-15) for v in values):
            raise ConfigError(f"{source}: field 'grid.{name}': a margin sweep must include the "
                              f"nominal value {nominal[name]!r} (factor 1; the margins are read "
                              f"from it)")


def format_range(margin: Margin, relative: bool) -> str:
    """``0.5x .. ≥4x`` (factors of the nominal value) or ``0 .. 0.3`` (values); ``fails``
    when the nominal point fails."""
    if margin.low is None:
        return "fails at nominal"

    def show(value: float) -> str:
        if relative and margin.nominal != 0:
            return f"{value / margin.nominal:.3g}x"
        return f"{value:.3g}"

    low = ("≤" if margin.low_at_edge else "") + show(margin.low)
    high = ("≥" if margin.high_at_edge else "") + show(margin.high)
    return f"{low} .. {high}"
