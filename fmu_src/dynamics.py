"""Equations of motion of the Aero 2 (paper eqs. 1-7 in the general form of docs/model.md).

    M(q) q'' + C(q, q') q' + F q' + G(q) + f_c(psi') = tau,   tau = D_t Lambda w

with M = diag(Jp + c, Jy + c cos^2 theta), c = m_h l_cm^2, C of eq. 4,
G = [m_h g l_cm cos theta + K_sp sin theta, 0], f_c = [0, Fc_yaw tanh(psi'/omega_c_yaw)] and
w the voltage that reaches the rotors: w = sat(V) + d, or its first-order lag
w' = (sat(V) + d - w) / tau_rotor when ``tau_rotor`` > 0.

Everything here is scalar ``math``: for 2x2 algebra numpy's per-call overhead costs more
than the arithmetic (docs/performance.md has what a step costs).
"""
from __future__ import annotations

import math

from .parameters import PlantParameters

State = tuple[float, float, float, float, float, float]
"""(theta rad, psi rad, theta_dot rad/s, psi_dot rad/s, w_p V, w_y V)."""


def saturate(value: float, limit: float) -> float:
    """``value`` clamped to [-limit, limit]."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


class Aero2Dynamics:
    """The right-hand side of the Aero 2 model, with its constants computed once.

    Parameters
    ----------
    params : PlantParameters
        The physical parameters.
    """

    def __init__(self, params: PlantParameters) -> None:
        self.params = params
        c = params.m_h * params.l_cm**2
        self.coupling_inertia = c
        self.pitch_inertia = params.Jp + c
        self.gravity_torque = params.m_h * params.g * params.l_cm
        # Torque per volt, N*m/V: tau = D_t * Lambda * w.
        self.b_pp = params.D_t * params.Kpp
        self.b_py = params.D_t * params.Kpy
        self.b_yp = params.D_t * params.Kyp
        self.b_yy = params.D_t * params.Kyy

    def inertia(self, theta: float) -> tuple[float, float]:
        """Diagonal of M(q), kg*m^2."""
        cos_theta = math.cos(theta)
        return self.pitch_inertia, self.params.Jy + self.coupling_inertia * cos_theta * cos_theta

    def torques(self, w_p: float, w_y: float) -> tuple[float, float]:
        """Pitch and yaw torque, N*m, of rotor voltages ``w_p``, ``w_y`` (V)."""
        return self.b_pp * w_p + self.b_py * w_y, self.b_yp * w_p + self.b_yy * w_y

    def accelerations(
        self, theta: float, theta_dot: float, psi_dot: float, tau_p: float, tau_y: float
    ) -> tuple[float, float]:
        """theta'' and psi'' (rad/s^2) under torques ``tau_p``, ``tau_y`` (N*m)."""
        p = self.params
        sin_theta = math.sin(theta)
        cos_theta = math.cos(theta)
        c_sc = self.coupling_inertia * sin_theta * cos_theta
        gravity = self.gravity_torque * cos_theta + p.K_sp * sin_theta
        theta_ddot = (tau_p - c_sc * psi_dot * psi_dot - p.Dp * theta_dot - gravity) / self.pitch_inertia
        yaw_torque = tau_y + 2.0 * c_sc * psi_dot * theta_dot - p.Dy * psi_dot
        if p.Fc_yaw > 0.0:
            yaw_torque -= p.Fc_yaw * math.tanh(psi_dot / p.omega_c_yaw)
        yaw_inertia = p.Jy + self.coupling_inertia * cos_theta * cos_theta
        return theta_ddot, yaw_torque / yaw_inertia

    def derivatives(self, state: State, u_p: float, u_y: float) -> State:
        """d(state)/dt with rotor input voltages ``u_p = sat(Vp) + dVp``, ``u_y`` (V)."""
        theta, _psi, theta_dot, psi_dot, w_p, w_y = state
        tau_rotor = self.params.tau_rotor
        if tau_rotor > 0.0:
            dw_p = (u_p - w_p) / tau_rotor
            dw_y = (u_y - w_y) / tau_rotor
        else:
            w_p, w_y, dw_p, dw_y = u_p, u_y, 0.0, 0.0
        tau_p = self.b_pp * w_p + self.b_py * w_y
        tau_y = self.b_yp * w_p + self.b_yy * w_y
        theta_ddot, psi_ddot = self.accelerations(theta, theta_dot, psi_dot, tau_p, tau_y)
        return theta_dot, psi_dot, theta_ddot, psi_ddot, dw_p, dw_y
