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

    The beam meets its end-stops (``params.theta_stop``) without rebound: at the end of a
    substep that took it past one, the pitch is the stop's and a rate into it is 0; it
    leaves when the torques pull it back.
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
        """The state after ``h`` seconds with the inputs held (classical RK4 substeps; with
        static friction, an axis that slowed to rest sticks at the end of a substep,
        :meth:`fmu_src.dynamics.Aero2Dynamics.sticks`; the pitch stays within its stops)."""
        u_p, u_y = self.rotor_inputs(Vp, Vy, dVp, dVy)
        substeps = max(1, math.ceil(h / self.max_substep - 1e-9))
        dt = h / substeps
        f = self.dynamics.rates
        sticks = self.dynamics.sticks if self.dynamics.stiction else None
        lagged = self.params.tau_rotor > 0.0
        stop = self.params.theta_stop
        x0, x1, x2, x3, x4, x5 = state
        a, b = 0.5 * dt, dt / 6.0
        # The stages' rates unpacked into locals: a subscript per use costs more than the
        # arithmetic it feeds (docs/performance.md).
        for _ in range(substeps):
            k10, k11, k12, k13, k14, k15 = f(x0, x1, x2, x3, x4, x5, u_p, u_y)
            k20, k21, k22, k23, k24, k25 = f(x0 + a * k10, x1 + a * k11, x2 + a * k12,
                                             x3 + a * k13, x4 + a * k14, x5 + a * k15, u_p, u_y)
            k30, k31, k32, k33, k34, k35 = f(x0 + a * k20, x1 + a * k21, x2 + a * k22,
                                             x3 + a * k23, x4 + a * k24, x5 + a * k25, u_p, u_y)
            k40, k41, k42, k43, k44, k45 = f(x0 + dt * k30, x1 + dt * k31, x2 + dt * k32,
                                             x3 + dt * k33, x4 + dt * k34, x5 + dt * k35, u_p, u_y)
            x0 += b * (k10 + 2.0 * (k20 + k30) + k40)
            x1 += b * (k11 + 2.0 * (k21 + k31) + k41)
            x2 += b * (k12 + 2.0 * (k22 + k32) + k42)
            x3 += b * (k13 + 2.0 * (k23 + k33) + k43)
            x4 += b * (k14 + 2.0 * (k24 + k34) + k44)
            x5 += b * (k15 + 2.0 * (k25 + k35) + k45)
            if sticks is not None:  # an axis that slowed to rest under static friction stops
                x2, x3 = sticks((x0, x1, x2, x3, x4, x5) if lagged else (x0, x1, x2, x3, u_p, u_y),
                                (k10, k11))
            # The end-stops: a plastic contact, resolved once per substep (2 ms at most). A
            # run that never reaches one is unchanged to the bit.
            if x0 > stop:
                x0 = stop
                if x2 > 0.0:
                    x2 = 0.0
            elif x0 < -stop:
                x0 = -stop
                if x2 < 0.0:
                    x2 = 0.0
        if not lagged:
            # Without lag the rotors follow the input at once; keep that in the state for logs.
            x4, x5 = u_p, u_y
        return (x0, x1, x2, x3, x4, x5)

    def equilibrium_pitch(self, Vp: float, Vy: float) -> float:
        """Steady pitch angle (rad) under constant voltages, from K_sp sin(theta -
        theta_rest) = tau_p (without friction: with static friction the beam may rest
        anywhere the torques balance within +-Fs_pitch).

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
        return p.theta_rest + math.asin(ratio)
