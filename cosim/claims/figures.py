"""The figures a claim is judged on, from a run's flat metrics (:mod:`cosim.report.metrics`,
on the true angles), with the smallest difference of each that matters (its floor).

Angle figures (rad) have one encoder count of the plant as their floor: a difference below
what one reading resolves is not one the Aero 2 can show. Voltage figures are compared as
log ratios, with 5 % as their floor (:data:`RATIO_FLOOR`). Times have their own floors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import Scenario

RATIO_FLOOR = math.log(1.05)
"""A voltage figure's floor: 5 % (as the log ratio the figure is compared in)."""
SETTLING_FLOOR_SAMPLES = 2
"""A settling time's floor, in samples of the loop."""
OUTSIDE_LAYER_FLOOR = 0.1
"""s: a time outside the boundary layer shorter than this is no reaching phase (the rotors
alone take 0.165 s to follow a command)."""

Metrics = dict[str, float]


def _count(counts: int) -> float:
    return 2 * math.pi / counts if counts > 0 else 0.0


def coarser_count(scenario: Scenario) -> float:
    """rad: one count of the coarser of the plant's encoders (0 for exact angles)."""
    p = scenario.plant_parameters()
    return max(_count(p.counts_pitch), _count(p.counts_yaw))


def yaw_count(scenario: Scenario) -> float:
    """rad: one count of the plant's yaw encoder (0 for an exact angle)."""
    return _count(scenario.plant_parameters().counts_yaw)


@dataclass(frozen=True)
class Figure:
    """One figure of a run.

    Attributes
    ----------
    label : str
        What it is, with its unit, for tables.
    unit : str
        The effect's unit in reports (``%`` for ratio figures).
    ratio : bool
        Compared as a log ratio (a positive voltage figure).
    value : callable
        (flat metrics, scenario) -> the figure.
    floor : callable
        scenario -> the smallest difference that matters (log units for ratio figures).
    """

    label: str
    unit: str
    ratio: bool
    value: Callable[[Metrics, Scenario], float]
    floor: Callable[[Scenario], float]


def _worse_steady(m: Metrics, _s: Scenario) -> float:
    return max(m["theta.steady_state_band"], m["psi.steady_state_band"])


def _rmse(m: Metrics, _s: Scenario) -> float:
    return math.sqrt(0.5 * (m["theta.rmse"] ** 2 + m["psi.rmse"] ** 2))


def _outside_layer(m: Metrics, s: Scenario) -> float:
    return (2.0 - m["theta.boundary_layer_fraction"] - m["psi.boundary_layer_fraction"]) * s.duration


FIGURES = {
    "steady_error": Figure("steady |e|, the worse axis (rad)", "rad", False, _worse_steady,
                           coarser_count),
    "steady_error_psi": Figure("steady |e| psi (rad)", "rad", False,
                               lambda m, s: m["psi.steady_state_band"], yaw_count),
    "rmse": Figure("RMSE of both axes (rad)", "rad", False, _rmse, coarser_count),
    "rmse_psi": Figure("RMSE psi (rad)", "rad", False, lambda m, s: m["psi.rmse"], yaw_count),
    "effort": Figure("effort, both motors (V^2 s)", "%", True,
                     lambda m, s: m["Vp.effort"] + m["Vy.effort"], lambda s: RATIO_FLOOR),
    "chattering": Figure("voltage power above 10 Hz, both motors (V^2)", "%", True,
                         lambda m, s: m["Vp.power_above_10hz"] + m["Vy.power_above_10hz"],
                         lambda s: RATIO_FLOOR),
    "oscillation": Figure("sustained oscillation in the steady window, the larger axis (rad)",
                          "rad", False,
                          lambda m, s: max(m["theta.oscillation_amplitude"],
                                           m["psi.oscillation_amplitude"]),
                          coarser_count),
    "outside_layer": Figure("time outside the boundary layer, both axes (s)", "s", False,
                            _outside_layer, lambda s: OUTSIDE_LAYER_FLOOR),
    "settling": Figure("settling time, the slower axis (s)", "s", False,
                       lambda m, s: max(m["theta.settling_time"], m["psi.settling_time"]),
                       lambda s: SETTLING_FLOOR_SAMPLES * s.step),
}
"""Every figure by name. Larger is worse for each of them."""


def figure(name: str, source: object = "claims file") -> Figure:
    """The figure called ``name`` (ConfigError naming ``source`` and the known ones)."""
    if name not in FIGURES:
        raise ConfigError(f"{source}: unknown figure {name!r}: use one of {', '.join(FIGURES)}")
    return FIGURES[name]


def transform(fig: Figure, value: float) -> float:
    """The value a figure is compared in: its log for a ratio figure (nan when not > 0)."""
    if not fig.ratio:
        return value
    return math.log(value) if value > 0 else math.nan


def untransform(fig: Figure, compared: float) -> float:
    """A figure back from the value it is compared in (the exp of a ratio figure's log)."""
    return math.exp(compared) if fig.ratio else compared


def shown(fig: Figure, effect: float) -> float:
    """An effect in the unit reports give: % for a ratio figure (from its log ratio)."""
    return 100.0 * math.expm1(effect) if fig.ratio else effect
