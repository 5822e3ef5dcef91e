"""The closed loop of a scenario as the co-simulation samples it, written as one-step maps of
the project's own code: the unit, i.e. the plant with its transport delays and sensors
(:mod:`fmu_src.unit`), the scenario's estimator (:mod:`fmu_src.estimation`) and the
controller (:mod:`fmu_src.control`, :mod:`fmu_src.baselines`), built from a scenario by
:mod:`cosim.analysis.parts`. No equation of the model is written here:
:mod:`cosim.analysis.linearise` differentiates these maps numerically.

The sampled-data semantics are the default system's (``cosim/master/systems/
aero2_ipbsmc.toml``, Gauss-Seidel order estimator, controller, plant; docs/model.md,
"Sampling"): at t_k the sensors report the plant at t_k, the estimator turns that reading
and the voltages applied over the last step into the estimate of t_k, the controller
evaluates its law from that estimate and holds its voltages over [t_k, t_k + h], and the
plant integrates them (after the command delay; RK4, its rotor lag included).
:func:`simulate` steps the loop exactly so (tests/test_linear.py checks it against the
co-simulation of the FMUs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import root

from cosim.exceptions import ConfigError
from fmu_src.control import voltage_of_torque
from fmu_src.dynamics import Aero2Dynamics
from fmu_src.parameters import PlantParameters
from fmu_src.plant import initial_state
from fmu_src.unit import Aero2Unit

AXES = ("theta", "psi")
PLANT_STATE = ("theta", "psi", "theta_dot", "psi_dot", "w_p", "w_y")
MEASUREMENTS = ("theta_enc", "psi_enc", "theta_rate", "psi_rate")
ESTIMATES = ("theta", "psi", "theta_dot", "psi_dot")
VOLTAGES = ("Vp", "Vy")
MEMORIES = ("rate_channels", "command_delay", "measurement_delay")
"""What the unit remembers between samples (:attr:`fmu_src.unit.Aero2Unit.histories`)."""
MEMORY_STRIDES = (3, 3, 5)
"""Entries per sample of each of those histories, the first one its time: the encoder
readings (t, theta, psi), the commands (t, Vp, Vy), the plant's samples (t, theta, psi,
theta', psi')."""

Reference = tuple[float, float, float]
"""(r rad, r' rad/s, r'' rad/s^2) of one axis at one instant."""

class SampledLoop:
    """The loop of unit, estimator and controller as maps on flat states.

    States are numpy vectors. The unit block's is the plant state (:data:`PLANT_STATE`)
    followed by the values its histories hold between samples (:data:`MEMORIES`; their
    times left out: the maps are time-invariant, all taken at one sample time): the encoder
    readings of the rate channels (a count difference over ``rate_window`` is a FIR filter
    on them), the commands still on their way, the plant's samples the measurement delay
    still needs. The estimator's and
    the controller's are their own state tuples; the closed loop's is the three of them and
    the voltages of the last step (the estimator's ``u_prev``), in that order
    (:meth:`split`).

    Parameters
    ----------
    plant : PlantParameters
        The plant's parameters.
    model : PlantParameters
        The controller's model: its (D_t Lambda)^-1 decouples the axes.
    estimator, controller
        Objects with ``initial_state`` and ``step`` (fmu_src's interface).
    h : float
        The loop's sample time, s.
    reference : tuple of Reference
        The (pitch, yaw) reference the maps hold constant.
    """

    def __init__(self, plant: PlantParameters, model: PlantParameters, estimator: Any,
                 controller: Any, h: float, reference: tuple[Reference, Reference]) -> None:
        self.parameters, self.model, self.h = plant, model, h
        self.estimator, self.controller, self.reference = estimator, controller, reference
        self.unit = Aero2Unit(plant)
        self.voltage_of_torque = np.reshape(voltage_of_torque(model), (2, 2))
        """(D_t Lambda)^-1 of the model, V/(N*m): the law's decoupling."""
        self.torques = Aero2Dynamics(model).torques
        """torques(Vp, Vy) -> (tau_theta, tau_psi), N*m, of the model: the axis torques the
        controller's voltages ask for."""
        self._time, self._times = _memory_times(plant, h)
        self.memory_names = tuple(f"{memory}[{i}]" for memory, times, stride
                                  in zip(MEMORIES, self._times, MEMORY_STRIDES)
                                  for i in range(len(times) * (stride - 1)))
        """Names of the unit block's states after the plant's."""
        probe = (0.0, 0.0, 0.0, 0.0)
        self.sizes = (len(PLANT_STATE) + len(self.memory_names),
                      len(estimator.initial_state(probe)),
                      len(controller.initial_state(probe, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))),
                      len(VOLTAGES))

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """A closed-loop state as (unit block, estimator, controller, last voltages)."""
        return np.split(np.asarray(x, dtype=float), np.cumsum(self.sizes)[:-1])

    def rest_block(self, plant_state: Sequence[float], voltages: Sequence[float]) -> np.ndarray:
        """The unit block's state of a plant held at rest in ``plant_state`` under
        ``voltages`` (V) for long enough: every history holds that state and those voltages."""
        held = (plant_state[:2], voltages, plant_state[:4])  # in the order of MEMORIES
        return np.concatenate([np.asarray(plant_state, dtype=float),
                               *(np.tile(values, len(times))
                                 for values, times in zip(held, self._times))])

    def _measure(self, xp: np.ndarray) -> np.ndarray:
        # The block's memory loaded into the unit's histories (each entry with its time),
        # then the sample taken: :meth:`_advance` goes on from there.
        values = iter(map(float, xp[len(PLANT_STATE):]))
        self.unit.histories = tuple(
            tuple(v for t in times for v in (t, *(next(values) for _ in range(stride - 1))))
            for times, stride in zip(self._times, MEMORY_STRIDES))
        return np.array(self.unit.measure(tuple(map(float, xp[:len(PLANT_STATE)])), self._time))

    def _advance(self, xp: np.ndarray, voltages: Sequence[float]) -> np.ndarray:
        # The step after :meth:`_measure` of the same state: the plant, then the histories'
        # values without their times.
        state = self.unit.step(tuple(map(float, xp[:len(PLANT_STATE)])), self._time, self.h,
                               float(voltages[0]), float(voltages[1]), 0.0, 0.0)
        memory = [v for history, stride in zip(self.unit.histories, MEMORY_STRIDES)
                  for i, v in enumerate(history) if i % stride]
        return np.array([*state, *memory])

    def plant_map(self, xp: np.ndarray, voltages: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(measurement at t_k, :data:`MEASUREMENTS`; unit block's state at t_k+1) of the
        unit block under ``voltages`` (V) sent at t_k."""
        y = self._measure(xp)
        return y, self._advance(xp, voltages)

    def estimator_map(self, xe: np.ndarray, y: Sequence[float],
                      u_prev: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(estimate at t_k, estimator state at t_k+1) from the measurement ``y`` and the
        voltages ``u_prev`` (V) applied over the last step."""
        estimate, state = self.estimator.step(tuple(map(float, y)), tuple(map(float, u_prev)),
                                              tuple(map(float, xe)), self.h)
        return np.array(estimate), np.array(state)

    def controller_map(self, xc: np.ndarray, estimate: Sequence[float]) -> tuple[Any, np.ndarray]:
        """(the law's output at t_k, controller state at t_k+1) from the estimate."""
        out, state = self.controller.step(tuple(map(float, estimate)), *self.reference,
                                          tuple(map(float, xc)), self.h)
        return out, np.array(state, dtype=float)

    def sample(self, x: np.ndarray) -> tuple[Any, np.ndarray]:
        """(the law's output at t_k, the closed loop's state at t_k+1) of its state at t_k."""
        xp, xe, xc, u_prev = self.split(x)
        estimate, xe_next = self.estimator_map(xe, self._measure(xp), u_prev)
        out, xc_next = self.controller_map(xc, estimate)
        voltages = (out.Vp, out.Vy)
        return out, np.concatenate([self._advance(xp, voltages), xe_next, xc_next, voltages])

    def closed_loop_map(self, x: np.ndarray) -> np.ndarray:
        """The closed loop's state at t_k+1 from its state at t_k."""
        return self.sample(x)[1]


def _memory_times(params: PlantParameters, h: float) -> tuple[float, tuple[tuple[float, ...], ...]]:
    """A sample time t_M of a run of the unit (at rest) past its start, and the times of the
    entries each of its histories holds just before the sample at t_M: the first sample
    after its window and delays whose histories hold as many entries as at the next one,
    so that the maps, which go from the one to the other, keep their size (rounding of k h
    against a delay of whole samples moves the oldest, unused entry in and out)."""
    unit = Aero2Unit(params)
    state = initial_state()
    longest = max(params.rate_window, params.delay_command, params.delay_measurement)
    before = None
    for k in range(10 * (math.ceil(longest / h) + 3)):
        histories = unit.histories
        if before is not None and k > longest / h + 3 and \
                [len(x) for x in histories] == [len(x) for x in before]:
            return (k - 1) * h, tuple(tuple(history[::stride]) for history, stride
                                      in zip(before, MEMORY_STRIDES))
        before = histories
        unit.measure(state, k * h)
        state = unit.step(state, k * h, h, 0.0, 0.0, 0.0, 0.0)
    raise RuntimeError(f"the unit's histories do not settle to one size (h = {h} s)")


@dataclass(frozen=True)
class OperatingPoint:
    """The equilibrium of the loop with its references at rest.

    Attributes
    ----------
    state : numpy.ndarray
        The closed loop's state (:meth:`SampledLoop.split`), a fixed point of its map.
    output : ControlOutput
        The law's output there: the feed-forward voltages (V) that hold the plant.
    """

    state: np.ndarray
    output: Any

    def describe(self, loop: SampledLoop) -> dict[str, Any]:
        """The point for linear.json, units in the names."""
        plant = self.state[:len(PLANT_STATE)]
        return {"theta_rad": plant[0], "psi_rad": plant[1], "theta_dot_rad_s": plant[2],
                "psi_dot_rad_s": plant[3], "theta_ref_rad": loop.reference[0][0],
                "psi_ref_rad": loop.reference[1][0], "Vp_V": self.output.Vp,
                "Vy_V": self.output.Vy,
                "controller_state": loop.split(self.state)[2].tolist()}


def operating_point(loop: SampledLoop, tolerance: float = 1e-10) -> OperatingPoint:
    """The loop's fixed point near the plant at rest on the references.

    Starts from the plant at rest on the references with the law's feed-forward voltages
    in the rotors, the estimator and controller started there as their FMUs start, and
    solves x = F(x) for the closed-loop map F (the integrators take up any mismatch between
    the controller's model and the plant).

    Raises
    ------
    ConfigError
        If no fixed point is found, or the law's demand saturates there (a linear model
        inside the limits would then describe nothing the loop does).
    """
    (theta, *_), (psi, *_) = loop.reference
    y = np.array([theta, psi, 0.0, 0.0])
    xe = np.array(loop.estimator.initial_state(tuple(y)))
    estimate, _ = loop.estimator.step(tuple(y), (0.0, 0.0), tuple(xe), 0.0)
    xc = np.array(loop.controller.initial_state(estimate, *loop.reference), dtype=float)
    out, _ = loop.controller_map(xc, estimate)
    block = loop.rest_block((theta, psi, 0.0, 0.0, out.Vp, out.Vy), (out.Vp, out.Vy))
    guess = np.concatenate([block, xe, xc, [out.Vp, out.Vy]])
    solution = root(lambda x: loop.closed_loop_map(x) - x, guess, method="hybr",
                    options={"xtol": 1e-14})
    x = solution.x
    residual = float(np.max(np.abs(loop.closed_loop_map(x) - x)))
    if not residual <= tolerance:
        raise ConfigError(f"the loop has no equilibrium near the plant at rest on the references "
                          f"(theta {theta:g} rad, psi {psi:g} rad): {solution.message.strip()} "
                          f"(residual {residual:.3g})")
    out = loop.sample(x)[0]
    if out.saturated:
        raise ConfigError(f"the law's demand saturates at the operating point (Vp "
                          f"{out.Vp_demand:.3g} V, Vy {out.Vy_demand:.3g} V against +-"
                          f"{loop.model.V_max:g} V): no linear model inside the limits")
    return OperatingPoint(x, out)


SIMULATED = ("time", "theta_true", "psi_true", "theta_dot_true", "psi_dot_true", "theta_ref",
             "psi_ref", *MEASUREMENTS, "theta_est", "psi_est", "theta_dot_est", "psi_dot_est",
             "Vp", "Vy")


def simulate(loop: SampledLoop, plant_state: Sequence[float], references: tuple[Any, Any],
             steps: int, torque: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Step the loop as the co-simulation does and record it.

    The estimator and the controller start from the first sample as their FMUs do (the
    estimator's first step repeats initialisation's instant, h = 0), the unit starts as the
    plant FMU's does (its sensors counting, its delays in motion, from before the run) and
    stamps each sample with the previous one's time plus h.

    Parameters
    ----------
    loop : SampledLoop
        The loop (its plant, estimator and controller; its maps' constant reference is not used).
    plant_state : sequence of float
        The plant's initial state (:data:`PLANT_STATE`).
    references : (pitch, yaw)
        Objects with ``evaluate(t) -> (r, r', r'')``: the scenario's references, or
        constant ones.
    steps : int
        Samples to run.
    torque : numpy.ndarray, optional
        (steps, 2) axis torques, N*m, added to the controller's demand at the plant input
        (as voltages through the model's decoupling, after the limit), the loop's break
        point.

    Returns
    -------
    dict
        One array per name of :data:`SIMULATED`, row k at t_k = k h.
    """
    h, estimator, controller = loop.h, loop.estimator, loop.controller
    unit = Aero2Unit(loop.parameters)
    state = tuple(float(v) for v in plant_state)
    y = unit.measure(state, 0.0)
    refs = tuple(r.evaluate(0.0) for r in references)
    xe = estimator.initial_state(y)
    estimate, xe = estimator.step(y, (0.0, 0.0), xe, 0.0)
    xc = controller.initial_state(estimate, *refs)
    u_prev = controller.step(estimate, *refs, xc, 0.0)[0][:2]
    rows = np.zeros((steps, len(SIMULATED)))
    interval, sample_time = 0.0, 0.0
    for k in range(steps):
        t = k * h
        if k:
            y = unit.measure(state, sample_time)
            refs = tuple(r.evaluate(t) for r in references)
        estimate, xe = estimator.step(y, u_prev, xe, interval)
        out, xc = controller.step(estimate, *refs, xc, h)
        d = (0.0, 0.0) if torque is None else loop.voltage_of_torque @ torque[k]
        rows[k] = (t, *state[:4], refs[0][0], refs[1][0], *y, *estimate, out.Vp, out.Vy)
        state = unit.step(state, t, h, out.Vp, out.Vy, float(d[0]), float(d[1]))
        u_prev, interval, sample_time = (out.Vp, out.Vy), h, t + h
    return {name: rows[:, i] for i, name in enumerate(SIMULATED)}
