"""The Aero 2 plant as a sampled system: zero-order-hold voltages in, the next state out
(what its sensors report of a state: :mod:`fmu_src.sensing`).

This is the code the plant FMU, the real-time emulator and the direct simulation all run.
"""
from __future__ import annotations

import math

from .dynamics import Aero2Dynamics, State, saturate
from .parameters import PlantParameters

MAX_SUBSTEP = 0.002
"""Longest internal RK4 step, s. Measured error against a 1e-12-tolerance solve_ivp over the
default scenario: below 1e-9 rad for any communication step from 1 to 20 ms
(tests/test_plant_accuracy.py)."""


def initial_state(theta_0: float = 0.0, psi_0: float = 0.0,
                  theta_dot_0: float = 0.0, psi_dot_0: float = 0.0) -> State:
    """A plant state at rest in the rotor lag (w = 0 V)."""
    return (theta_0, psi_0, theta_dot_0, psi_dot_0, 0.0, 0.0)


class Aero2Plant:
    """Advance the Aero 2 over one communication step with held inputs.

    Parameters
    ----------
    params : PlantParameters
        The physical parameters.
    max_substep : float, optional
        Longest RK4 step inside one communication step, s.
    """

    def __init__(self, params: PlantParameters, max_substep: float = MAX_SUBSTEP) -> None:
        self.params = params
        self.dynamics = Aero2Dynamics(params)
        self.max_substep = max_substep

    def rotor_inputs(self, Vp: float, Vy: float, dVp: float, dVy: float) -> tuple[float, float]:
        """Voltages that drive the rotors: the limited command plus the matched disturbance, V."""
        v_max = self.params.V_max
        return saturate(Vp, v_max) + dVp, saturate(Vy, v_max) + dVy

    def step(self, state: State, Vp: float, Vy: float, dVp: float, dVy: float, h: float) -> State:
        """The state after ``h`` seconds with the inputs held (classical RK4 substeps)."""
        u_p, u_y = self.rotor_inputs(Vp, Vy, dVp, dVy)
        substeps = max(1, math.ceil(h / self.max_substep - 1e-9))
        dt = h / substeps
        f = self.dynamics.rates
        x0, x1, x2, x3, x4, x5 = state
        for _ in range(substeps):
            k1 = f(x0, x1, x2, x3, x4, x5, u_p, u_y)
            a = 0.5 * dt
            k2 = f(x0 + a * k1[0], x1 + a * k1[1], x2 + a * k1[2], x3 + a * k1[3],
                   x4 + a * k1[4], x5 + a * k1[5], u_p, u_y)
            k3 = f(x0 + a * k2[0], x1 + a * k2[1], x2 + a * k2[2], x3 + a * k2[3],
                   x4 + a * k2[4], x5 + a * k2[5], u_p, u_y)
            k4 = f(x0 + dt * k3[0], x1 + dt * k3[1], x2 + dt * k3[2], x3 + dt * k3[3],
                   x4 + dt * k3[4], x5 + dt * k3[5], u_p, u_y)
            b = dt / 6.0
            x0 += b * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            x1 += b * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            x2 += b * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            x3 += b * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            x4 += b * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            x5 += b * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        if self.params.tau_rotor <= 0.0:
            # Without lag the rotors follow the input at once; keep that in the state for logs.
            x4, x5 = u_p, u_y
        return (x0, x1, x2, x3, x4, x5)

    def equilibrium_pitch(self, Vp: float, Vy: float) -> float:
        """Steady pitch angle (rad) under constant voltages, from K_sp sin(theta) = tau_p.

        Only for sets without the m_h g l_cm cos(theta) term and without a yaw inertia that
        changes with pitch (whose centrifugal torque k sin cos psi'^2 under the steady yaw
        rate this leaves out): raises ``ValueError`` for others, and when no equilibrium
        exists.
        """
        p = self.params
        if self.dynamics.gravity_torque != 0.0 or self.dynamics.coupling_inertia != 0.0:
            raise ValueError("equilibrium_pitch needs m_h = 0 and Jy_pitch = 0 (no gravity "
                             "term, no yaw inertia that changes with pitch)")
        tau_p, _ = self.dynamics.torques(*self.rotor_inputs(Vp, Vy, 0.0, 0.0))
        ratio = tau_p / p.K_sp if p.K_sp > 0 else math.inf
        if abs(ratio) > 1.0:
            raise ValueError(f"no pitch equilibrium: torque {tau_p:.4g} N*m exceeds K_sp")
        return math.asin(ratio)
