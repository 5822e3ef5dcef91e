"""Equations of motion of the Aero 2 (paper eqs. 1-7 in the general form of docs/model.md).

    M(q) q'' + C(q, q') q' + F q' + G(q) + f_c(psi') = tau,   tau = D_t Lambda w

with M = diag(Jp + c, Jy - Jy_pitch + k cos^2 theta), c = m_h l_cm^2, k = c + Jy_pitch (the
yaw inertia Jy + c cos^2 theta - Jy_pitch sin^2 theta, written with one cos^2 term), C of
eq. 4 with k in place of c (both follow from the kinetic energy 1/2 M q'.q'),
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
        # Everything that turns with pitch changes the yaw inertia: the paper's point mass
        # and the Aero 2's beam and rotors (Jy_pitch); only the point mass adds to pitch.
        self.coupling_inertia = c + params.Jy_pitch
        self.yaw_inertia_vertical = params.Jy - params.Jy_pitch
        """The yaw inertia less its cos^2 theta part (its value at theta = 90 deg), kg*m^2."""
        self.pitch_inertia = params.Jp + c
        self.gravity_torque = params.m_h * params.g * params.l_cm
        # Torque per volt, N*m/V: tau = D_t * Lambda * w.
        self.b_pp = params.D_t * params.Kpp
        self.b_py = params.D_t * params.Kpy
        self.b_yp = params.D_t * params.Kyp
        self.b_yy = params.D_t * params.Kyy
        self._build_rates()

    def inertia(self, theta: float) -> tuple[float, float]:
        """Diagonal of M(q), kg*m^2."""
        cos_theta = math.cos(theta)
        return self.pitch_inertia, self.yaw_inertia_vertical + self.coupling_inertia * cos_theta * cos_theta

    def torques(self, w_p: float, w_y: float) -> tuple[float, float]:
        """Pitch and yaw torque, N*m, of rotor voltages ``w_p``, ``w_y`` (V)."""
        return self.b_pp * w_p + self.b_py * w_y, self.b_yp * w_p + self.b_yy * w_y

    def accelerations(
        self, theta: float, theta_dot: float, psi_dot: float, tau_p: float, tau_y: float
    ) -> tuple[float, float]:
        """theta'' and psi'' (rad/s^2) under torques ``tau_p``, ``tau_y`` (N*m)."""
        return self._accelerations(theta, theta_dot, psi_dot, tau_p, tau_y)

    def derivatives(self, state: State, u_p: float, u_y: float) -> State:
        """d(state)/dt with rotor input voltages ``u_p = sat(Vp) + dVp``, ``u_y`` (V)."""
        return self.rates(*state, u_p, u_y)

    def _build_rates(self) -> None:
        """:attr:`rates` and the accelerations as closures over the constants: the plant's
        RK4 evaluates them four times a step, and locals cost less than attribute lookups
        (the arithmetic is the same, so are the results)."""
        p = self.params
        sin, cos, tanh = math.sin, math.cos, math.tanh
        coupling, pitch_inertia, gravity_torque = self.coupling_inertia, self.pitch_inertia, self.gravity_torque
        k_sp, d_p, d_y, j_y = p.K_sp, p.Dp, p.Dy, self.yaw_inertia_vertical
        fc_yaw, omega_c_yaw, tau_rotor = p.Fc_yaw, p.omega_c_yaw, p.tau_rotor
        b_pp, b_py, b_yp, b_yy = self.b_pp, self.b_py, self.b_yp, self.b_yy

        def accelerations(theta, theta_dot, psi_dot, tau_p, tau_y):
            sin_theta = sin(theta)
            cos_theta = cos(theta)
            c_sc = coupling * sin_theta * cos_theta
            gravity = gravity_torque * cos_theta + k_sp * sin_theta
            theta_ddot = (tau_p - c_sc * psi_dot * psi_dot - d_p * theta_dot - gravity) / pitch_inertia
            yaw_torque = tau_y + 2.0 * c_sc * psi_dot * theta_dot - d_y * psi_dot
            if fc_yaw > 0.0:
                yaw_torque -= fc_yaw * tanh(psi_dot / omega_c_yaw)
            yaw_inertia = j_y + coupling * cos_theta * cos_theta
            return theta_ddot, yaw_torque / yaw_inertia

        def rates(theta, _psi, theta_dot, psi_dot, w_p, w_y, u_p, u_y):
            if tau_rotor > 0.0:
                dw_p = (u_p - w_p) / tau_rotor
                dw_y = (u_y - w_y) / tau_rotor
            else:
                w_p, w_y, dw_p, dw_y = u_p, u_y, 0.0, 0.0
            theta_ddot, psi_ddot = accelerations(theta, theta_dot, psi_dot,
                                                 b_pp * w_p + b_py * w_y, b_yp * w_p + b_yy * w_y)
            return theta_dot, psi_dot, theta_ddot, psi_ddot, dw_p, dw_y

        self._accelerations = accelerations
        self.rates = rates
        """rates(theta, psi, theta_dot, psi_dot, w_p, w_y, u_p, u_y): :meth:`derivatives`
        with the state's six values as arguments."""
