"""The linear analysis of a scenario end to end (its loop, operating point, linear model,
each axis' margins and the closed loop's eigenvalues), what ``linear.json`` holds and the
table ``python -m cosim linear`` prints."""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import Scenario
from fmu_src.estimation import LevantDifferentiator

from .linearise import SMALL_STEP, LinearLoop, linearise
from .loop import AXES, OperatingPoint, SampledLoop, operating_point
from .parts import linear_plant, sampled_loop
from .margins import Margins, frequency_grid, frequency_response, loop_margins

UNIT_CIRCLE_TOLERANCE = 1e-9
"""|z| within this of 1 counts as on the unit circle (the integrators are exactly at z = 1)."""


@dataclass(frozen=True)
class LinearAnalysis:
    """One scenario's linear analysis (:func:`analyse`).

    Attributes
    ----------
    amplitude : tuple of float
        The error amplitude (rad, pitch and yaw) of Levant's secant gains; the small step of
        the plain Jacobian when ``levant_counts`` is 0 or the encoders are exact.
    omega : numpy.ndarray
        The frequency grid (rad/s) of the margins and the plots.
    responses : dict
        Each axis' loop's frequency response over ``omega``.
    """

    scenario: Scenario
    controller: str
    loop: SampledLoop
    point: OperatingPoint
    linear: LinearLoop
    loops: dict[str, ct.StateSpace]
    margins: dict[str, Margins]
    eigenvalues: np.ndarray
    levant_counts: float
    amplitude: tuple[float, float]
    omega: np.ndarray
    responses: dict[str, ct.FrequencyResponseData]
    label: str
    """The controller's name as shown: a variant's (:data:`cosim.scenarios.controllers.
    VARIANTS`), whose changed parameters the scenario holds, or ``controller``."""

    @property
    def spectral_radius(self) -> float:
        """The largest |eigenvalue| of the discrete closed loop."""
        return float(np.max(np.abs(self.eigenvalues)))

    @property
    def stable(self) -> bool:
        """Every eigenvalue of the discrete closed loop strictly inside the unit circle."""
        return self.spectral_radius < 1.0

    @property
    def growing(self) -> bool:
        """A mode of the discrete closed loop outside the unit circle. A mode on it (within
        :data:`UNIT_CIRCLE_TOLERANCE`) holds rather than grows: the error integral of a law
        with lambda_i = 0, which integrates but acts on nothing."""
        return self.spectral_radius > 1.0 + UNIT_CIRCLE_TOLERANCE


def analyse(scenario: Scenario, controller: str = "IPBSMC", levant_counts: float = 1.0,
            label: str | None = None) -> LinearAnalysis:
    """Linearise the scenario's loop with ``controller`` about its operating point.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its plant, controller model and gains, estimator, step, references).
    controller : str
        A name of :data:`cosim.analysis.loop.CONTROLLERS`.
    levant_counts : float
        The error amplitude of Levant's secant gains, in counts of the plant's encoders
        (0, or exact encoders: the plain Jacobian, the discrete sliding mode).
    label : str, optional
        The controller's name as shown (default ``controller``).

    Raises
    ------
    ConfigError
        For a negative amplitude, and as :func:`cosim.analysis.loop.sampled_loop` and
        :func:`cosim.analysis.loop.operating_point` do.
    """
    if not (math.isfinite(levant_counts) and levant_counts >= 0):
        raise ConfigError(f"--levant-amplitude {levant_counts!r}: must be a finite number of "
                          f"encoder counts >= 0")
    plant = scenario.plant_parameters()
    counts = (plant.counts_pitch, plant.counts_yaw)
    amplitude = tuple(levant_counts * 2.0 * math.pi / n if n > 0 and levant_counts > 0
                      else SMALL_STEP for n in counts)
    loop = sampled_loop(scenario, controller, plant=linear_plant(plant))
    point = operating_point(loop)
    linear = linearise(loop, point, amplitude)
    omega = frequency_grid(loop.h)
    loops = {axis: linear.loop_transfer(axis) for axis in AXES}
    responses = {axis: frequency_response(loops[axis], omega) for axis in AXES}
    return LinearAnalysis(scenario, controller, loop, point, linear, loops,
                          {axis: loop_margins(responses[axis]) for axis in AXES},
                          linear.closed_loop().poles(), levant_counts, amplitude, omega,
                          responses, label or controller)


def _finite(value: Any) -> Any:
    """``value`` for JSON: numpy scalars as floats, inf and nan as None (null)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _eigenvalue(z: complex, h: float) -> dict[str, float]:
    """A discrete eigenvalue and its continuous equivalent, s = ln(z) / h."""
    entry = {"real": z.real, "imag": z.imag, "modulus": abs(z)}
    if abs(z) > 0.0:
        s = cmath.log(z) / h
        entry.update(natural_frequency_rad_s=abs(s), damping=-s.real / abs(s) if abs(s) else 1.0)
    return entry


def _axis(analysis: LinearAnalysis, axis: str) -> dict[str, Any]:
    m, loop = analysis.margins[axis], analysis.loops[axis]
    poles = np.abs(loop.poles())
    return {
        "phase_margin_deg": m.phase_margin_deg, "gain_margin_db": m.gain_margin_db,
        "delay_margin_s": m.delay_margin_s, "crossover_rad_s": m.crossover_rad_s,
        "delay_margin_samples": math.floor(m.delay_margin_s / analysis.loop.h)
        if math.isfinite(m.delay_margin_s) else None,
        "phase_crossover_rad_s": m.phase_crossover_rad_s,
        "stability_margin": m.stability_margin, "stability_margin_rad_s": m.stability_margin_rad_s,
        "gain_crossovers": [{"rad_s": w, "phase_margin_deg": p} for w, p in m.crossovers],
        "phase_crossovers": [{"rad_s": w, "gain_margin_db": g} for w, g in m.phase_crossovers],
        "loop_states": loop.nstates,
        "loop_poles_outside_unit_circle": int(np.sum(poles > 1.0 + UNIT_CIRCLE_TOLERANCE)),
        "loop_poles_on_unit_circle": int(np.sum(np.abs(poles - 1.0) <= UNIT_CIRCLE_TOLERANCE)),
    }


def assumptions(analysis: LinearAnalysis) -> list[str]:
    """What the linear model assumes, in words (linear.json's ``assumptions``)."""
    loop, scenario, point = analysis.loop, analysis.scenario, analysis.point
    plant = scenario.plant_parameters()
    h = loop.h
    texts = [
        f"sampled-data loop as the co-simulation runs it: sample time {h:g} s, Gauss-Seidel "
        f"order estimator, controller, plant; the voltages held over each step (RK4 of the "
        f"plant with its rotor lag tau_rotor = {plant.tau_rotor:g} s); the estimator's "
        f"voltage input is the last step's",
        "loop broken at the plant input in the controller's axis coordinates: the torque "
        "demand of that axis (N*m), with the law's decoupling (D_t Lambda)^-1 (the "
        "controller's model) on the plant's side of the break, the other axis' loop "
        "closed; L = -(demand out)/(torque in), closed by negative feedback",
        f"operating point: the references at rest at their offsets (theta "
        f"{loop.reference[0][0]:g} rad, psi {loop.reference[1][0]:g} rad, rates 0), the "
        f"plant in equilibrium under the law's voltages (Vp {point.output.Vp:.4g} V, Vy "
        f"{point.output.Vy:.4g} V), estimator and controller at the loop's fixed point",
        f"encoders exact (the quantiser as its unit gain; the plant has "
        f"{plant.counts_pitch} / {plant.counts_yaw} counts/rev); the rate channels' count "
        f"difference over {plant.rate_window:g} s is a FIR filter on past readings (states)",
        "Coulomb and static friction taken out: a constant-size torque whose slope is 0 "
        "wherever the axis moves faster than omega_c (its slope at rest is the tanh's "
        "smoothing), and a stuck axis has no motion to linearise",
        "voltage limit and anti-windup: linearised inside the limits (the operating "
        "voltages are within +-V_max, so the integrals integrate)",
    ]
    if plant.delay_command > 0 or plant.delay_measurement > 0:
        texts.append(f"transport delays (commands {plant.delay_command:g} s, measurements "
                     f"{plant.delay_measurement:g} s) as the unit's histories, states of the "
                     f"model: a delay of whole samples a shift register, any other the "
                     f"unit's own piecewise-constant commands and interpolated samples")
    if isinstance(loop.estimator, LevantDifferentiator):
        if analysis.amplitude[0] > SMALL_STEP:
            texts.append(
                f"Levant's differentiator: the secant gain of its implicit step at an error "
                f"amplitude of {analysis.levant_counts:g} encoder count(s) (pitch "
                f"{analysis.amplitude[0]:.3g} rad, yaw {analysis.amplitude[1]:.3g} rad): "
                f"central differences whose steps move its error z0 + h z1 - f by that "
                f"amplitude (the encoder steps keep it out of its sliding band)")
        else:
            texts.append(
                "Levant's differentiator: its plain Jacobian, the discrete sliding mode "
                "(z1 = the backward difference), exact while |q''| <= 1.1 L and the "
                "encoders are exact")
    if analysis.controller in ("IPBSMC", "SMC"):
        texts.append("switching term gamma tanh(s/phi) linearised at s = 0: slope gamma/phi")
    if analysis.controller == "IPBSMC":
        texts.append("passivity term -1/2 M' s: a product of M' (proportional to theta', 0 "
                     "at rest) and s (0 at rest), so it has no linear part: the law with and "
                     "without it has one linear model")
    return texts


def report(analysis: LinearAnalysis) -> dict[str, Any]:
    """The content of linear.json (finite numbers; null for an infinite or missing one)."""
    loop = analysis.loop
    estimator_method = analysis.scenario.estimator_values["method"]
    order = np.argsort(-np.abs(analysis.eigenvalues))
    content: dict[str, Any] = {
        "scenario": analysis.scenario.name, "controller": analysis.label,
        "estimator": estimator_method, "sample_time_s": loop.h,
        "stable": analysis.stable, "spectral_radius": analysis.spectral_radius,
        **{axis: _axis(analysis, axis) for axis in AXES},
        "operating_point": analysis.point.describe(loop),
        "levant_amplitude_counts": analysis.levant_counts,
        "closed_loop_states": len(analysis.eigenvalues),
        "closed_loop_eigenvalues": [_eigenvalue(complex(analysis.eigenvalues[i]), loop.h)
                                    for i in order],
        "assumptions": assumptions(analysis),
    }
    return _finite(content)


def table(analysis: LinearAnalysis) -> str:
    """The short table the command prints."""
    s = analysis.scenario
    lines = [f"linear analysis of {s.name}: {analysis.label}, "
             f"{s.estimator_values['method']} estimator, h = {analysis.loop.h * 1e3:g} ms",
             f"{'axis':<6} {'phase margin':>13} {'gain margin':>12} {'delay margin':>13} "
             f"{'crossover':>12}"]
    for axis in AXES:
        m = analysis.margins[axis]
        lines.append(f"{axis:<6} {m.phase_margin_deg:>9.1f} deg {m.gain_margin_db:>9.1f} dB "
                     f"{m.delay_margin_s * 1e3:>10.1f} ms {m.crossover_rad_s:>6.2f} rad/s")
    lines.append(f"closed loop: {'stable' if analysis.stable else 'UNSTABLE'}, spectral radius "
                 f"{analysis.spectral_radius:.6f} ({len(analysis.eigenvalues)} states)")
    return "\n".join(lines)
