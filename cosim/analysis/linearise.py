"""The sampled loop's maps (:mod:`cosim.analysis.loop`) linearised by central finite
differences about an operating point, as discrete-time state-space blocks of python-control
(``dt = h``), and the loops made of them.

Two blocks, split where the loop is broken, at the plant input in the controller's axis
coordinates (docs/linear.md says why):

- ``plant``: the axis torque demands tau (N*m) in, through the model's decoupling
  (D_t Lambda)^-1 into the voltages held over the step, the unit: the plant with its rotor
  lag, its transport delays and its sensors (what the rate channels and the delays remember
  as states: a delay of whole samples is a shift register, one of a fraction of a sample
  the interpolation of :mod:`fmu_src.delays`), out the measurements and the true angles;
- ``controller``: the measurements in, the estimator, the law and the last step's voltages
  (the estimator's ``u_prev``, one sample of delay), out the law's torque demands D_t
  Lambda V (the model's).

Levant's differentiator is not differentiable where its error changes sign; its implicit
step is linear only within its discrete sliding band |a| <= 1.1 L h^2 (a few micro-radians),
which every encoder count leaves. Its differences are therefore taken with a step that moves
its error by a stated amplitude, one encoder count by default: its secant gain there, the
describing function of a limit cycle of that size (docs/linear.md). The estimators that are
linear give their exact matrices whatever the step.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import control as ct
import numpy as np

from .loop import (AXES, ESTIMATES, MEASUREMENTS, PLANT_STATE, VOLTAGES, OperatingPoint,
                   SampledLoop)

Map = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""f(x, u) -> (y, x_next): a block's output at t_k and its state at t_k+1."""

TORQUES = tuple(f"tau_{axis}" for axis in AXES)
DEMANDS = tuple(f"{name}_demand" for name in TORQUES)
TRUE_ANGLES = tuple(f"{axis}_true" for axis in AXES)
ESTIMATE_SIGNALS = tuple(f"{name}_est" for name in ESTIMATES)
PREVIOUS_VOLTAGES = tuple(f"{name}_prev" for name in VOLTAGES)
SMALL_STEP = 1e-7
"""Relative step of the differences of the smooth maps (RK4, tanh, the decoupling): their
second derivatives are of order 1, so the truncation error of central differences is about
1e-14 and the rounding error about 1e-16 / 1e-7."""


def jacobians(f: Map, x: np.ndarray, u: np.ndarray, dx: Sequence[float],
              du: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of ``f`` at (x, u) by central differences of steps ``dx``, ``du``:
    x_next = A x + B u, y = C x + D u to first order (to the secant at those steps)."""
    y0, x1 = f(x, u)

    def columns(point: np.ndarray, steps: Sequence[float],
                at: Callable) -> tuple[np.ndarray, np.ndarray]:
        state, output = np.zeros((len(x1), len(point))), np.zeros((len(y0), len(point)))
        for i, step in enumerate(steps):
            delta = np.zeros(len(point))
            delta[i] = step
            (y_plus, x_plus), (y_minus, x_minus) = f(*at(point + delta)), f(*at(point - delta))
            state[:, i] = (x_plus - x_minus) / (2.0 * step)
            output[:, i] = (y_plus - y_minus) / (2.0 * step)
        return state, output

    a, c = columns(x, dx, lambda moved: (moved, u))
    b, d = columns(u, du, lambda moved: (x, moved))
    return a, b, c, d


def _small_steps(point: np.ndarray) -> np.ndarray:
    return SMALL_STEP * np.maximum(1.0, np.abs(point))


def estimator_steps(state_names: Sequence[str], amplitude: tuple[float, float],
                    h: float) -> tuple[np.ndarray, np.ndarray]:
    """Steps of the estimator's differences: its states', then its inputs' (measurements,
    last voltages). An angle moves by that axis' ``amplitude`` (rad), a rate by
    amplitude / h (what moves the differentiator's error a = z0 + h z1 - f by the
    amplitude); voltages by a small step (the estimators are linear in them)."""
    def step(name: str) -> float:
        axis_amplitude = amplitude[1 if "psi" in name else 0]
        rate = name.startswith("z1") or name.endswith(("_dot", "_rate"))
        return axis_amplitude / h if rate else axis_amplitude

    return (np.array([step(name) for name in state_names]),
            np.array([*map(step, MEASUREMENTS), SMALL_STEP, SMALL_STEP]))


@dataclass(frozen=True)
class LinearLoop:
    """The loop's two linear blocks (module docstring) and its sample time h (s)."""

    plant: ct.StateSpace
    controller: ct.StateSpace
    h: float

    def loop_transfer(self, axis: str) -> ct.StateSpace:
        """L of ``axis`` ("theta" or "psi"): broken at that axis' torque demand at the plant
        input, the other axis' loop closed; L = -(demand out / torque in), so the loop is
        closed by negative feedback, 1 + L = 0 at its poles."""
        i = AXES.index(axis)
        other = 1 - i
        return ct.interconnect(
            [self.plant, self.controller],
            connections=[[f"plant.{TORQUES[other]}", f"controller.{DEMANDS[other]}"],
                         *([f"controller.{m}", f"plant.{m}"] for m in MEASUREMENTS)],
            inplist=[f"plant.{TORQUES[i]}"], outlist=[f"-controller.{DEMANDS[i]}"],
            ignore_outputs=[f"plant.{a}" for a in TRUE_ANGLES],
            inputs=[TORQUES[i]], outputs=[f"minus_{DEMANDS[i]}"], name=f"L_{axis}")

    def closed_loop(self) -> ct.StateSpace:
        """The closed loop, inputs torques added to the demands at the plant input (N*m),
        outputs the true angles (rad)."""
        return ct.interconnect(
            [self.plant, self.controller],
            connections=[*([f"plant.{t}", f"controller.{d}"] for t, d in zip(TORQUES, DEMANDS)),
                         *([f"controller.{m}", f"plant.{m}"] for m in MEASUREMENTS)],
            inplist=[f"plant.{t}" for t in TORQUES], outlist=[f"plant.{a}" for a in TRUE_ANGLES],
            inputs=list(TORQUES), outputs=list(TRUE_ANGLES), name="closed_loop")


def linearise(loop: SampledLoop, point: OperatingPoint,
              amplitude: tuple[float, float]) -> LinearLoop:
    """The loop linearised about ``point``; the estimator's differences with steps of
    ``amplitude`` (rad, pitch and yaw; :func:`estimator_steps`)."""
    xp, xe, xc, u_prev = loop.split(point.state)
    h = loop.h
    y, _ = loop.plant_map(xp, u_prev)
    estimate, _ = loop.estimator_map(xe, y, u_prev)
    demand = np.array(loop.torques(point.output.Vp, point.output.Vy))
    decouple = loop.voltage_of_torque

    def plant_map(x, tau):
        measured, x_next = loop.plant_map(x, decouple @ tau)
        return np.concatenate([measured, x[:2]]), x_next

    def estimator_map(x, inputs):
        return loop.estimator_map(x, inputs[:4], inputs[4:])

    def controller_map(x, inputs):
        out, x_next = loop.controller_map(x, inputs)
        return np.array([*loop.torques(out.Vp, out.Vy), out.Vp, out.Vy]), x_next

    plant = ct.ss(*jacobians(plant_map, xp, demand, _small_steps(xp), _small_steps(demand)), h,
                  inputs=list(TORQUES), outputs=[*MEASUREMENTS, *TRUE_ANGLES],
                  states=[*PLANT_STATE, *loop.memory_names], name="plant")
    state_steps, input_steps = estimator_steps(loop.estimator.state_names, amplitude, h)
    estimator = ct.ss(*jacobians(estimator_map, xe, np.concatenate([y, u_prev]),
                                 state_steps, input_steps), h,
                      inputs=[*MEASUREMENTS, *PREVIOUS_VOLTAGES], outputs=list(ESTIMATE_SIGNALS),
                      states=list(loop.estimator.state_names), name="estimator")
    law = ct.ss(*jacobians(controller_map, xc, estimate, _small_steps(xc), _small_steps(estimate)),
                h, inputs=list(ESTIMATE_SIGNALS), outputs=[*DEMANDS, *VOLTAGES],
                states=[f"law[{i}]" for i in range(len(xc))], name="law")
    last_voltages = ct.ss(np.zeros((2, 2)), np.eye(2), np.eye(2), np.zeros((2, 2)), h,
                          inputs=list(VOLTAGES), outputs=list(PREVIOUS_VOLTAGES),
                          states=list(PREVIOUS_VOLTAGES), name="last_voltages")
    controller = ct.interconnect([estimator, law, last_voltages], inplist=list(MEASUREMENTS),
                                 outlist=list(DEMANDS), inputs=list(MEASUREMENTS),
                                 outputs=list(DEMANDS), name="controller")
    return LinearLoop(plant, controller, h)
