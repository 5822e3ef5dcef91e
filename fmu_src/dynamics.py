"""Equations of motion of the Aero 2 (paper eqs. 1-7 in the general form of docs/model.md).

    M(q) q'' + C(q, q') q' + F q' + G(q) + f(q') = tau,   tau = D_t Lambda T(w)

with M = diag(Jp + c, Jy - Jy_pitch + k cos^2 theta), c = m_h l_cm^2, k = c + Jy_pitch (the
yaw inertia Jy + c cos^2 theta - Jy_pitch sin^2 theta, written with one cos^2 term), C of
eq. 4 with k in place of c (both follow from the kinetic energy 1/2 M q'.q'),
G = [m_h g l_cm cos theta + K_sp sin(theta - theta_rest), 0], the friction
f = [Fc_pitch tanh(theta'/omega_c_pitch), Fc_yaw tanh(psi'/omega_c_yaw)] and w the voltage
that reaches the rotors: w = sat(V) + d, or its first-order lag
w' = (sat(V) + d - w) / tau_rotor when ``tau_rotor`` > 0. T maps each rotor's voltage to
the voltage its thrust corresponds to: no thrust within the dead zone, the reverse gain
below it (:func:`thrust_voltage`; the identity by default).

Static friction (``Fs_pitch``, ``Fs_yaw`` > 0): an axis whose rate is exactly 0 stays at
rest while its other torques are within +-Fs (its acceleration is 0); the plant's
integrator puts an axis at rest when it slows below its omega_c with those torques within
+-Fs (:meth:`Aero2Dynamics.sticks`, used by :mod:`fmu_src.plant`). Karnopp's zero-velocity
band, with the band the width of the smooth Coulomb law.

Everything here is scalar ``math``: for 2x2 algebra numpy's per-call overhead costs more
than the arithmetic (docs/performance.md has what a step costs). Effects that are off cost
nothing: the closures are built for the effects the parameters switch on.
"""
from __future__ import annotations

import math

from .parameters import PlantParameters

State = tuple[float, float, float, float, float, float]
"""(theta rad, psi rad, theta_dot rad/s, psi_dot rad/s, w_p V, w_y V)."""


def thrust_voltage(w: float, deadzone: float, reverse: float) -> float:
    """The voltage whose ideal thrust a rotor at voltage ``w`` (V) gives: 0 within
    +-``deadzone``, ``w - deadzone`` above it, ``reverse * (w + deadzone)`` below it."""
    if w > deadzone:
        return w - deadzone
    if w < -deadzone:
        return reverse * (w + deadzone)
    return 0.0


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
        self.theta_rest = params.theta_rest
        """rad: the pitch at which the stiffness torque K_sp sin(theta - theta_rest) is 0."""
        self.linear_thrust = (params.deadzone_p == params.deadzone_y == 0.0
                              and params.reverse_thrust_p == params.reverse_thrust_y == 1.0)
        self.stiction = params.Fs_pitch > 0.0 or params.Fs_yaw > 0.0
        """Whether an axis can stick (the plant then checks :meth:`sticks` after each substep)."""
        self._build_rates()

    def inertia(self, theta: float) -> tuple[float, float]:
        """Diagonal of M(q), kg*m^2."""
        cos_theta = math.cos(theta)
        return self.pitch_inertia, self.yaw_inertia_vertical + self.coupling_inertia * cos_theta * cos_theta

    def gravity(self, theta: float, sin_theta: float, cos_theta: float) -> float:
        """G_pitch, N*m: the point mass' gravity and the stiffness about the rest pitch
        (``sin_theta``, ``cos_theta`` of ``theta``, which the caller has computed)."""
        rest = self.theta_rest
        return (self.gravity_torque * cos_theta
                + self.params.K_sp * (sin_theta if rest == 0.0 else math.sin(theta - rest)))

    def torques(self, w_p: float, w_y: float) -> tuple[float, float]:
        """Pitch and yaw torque, N*m, of rotor voltages ``w_p``, ``w_y`` (V)."""
        if not self.linear_thrust:
            p = self.params
            w_p = thrust_voltage(w_p, p.deadzone_p, p.reverse_thrust_p)
            w_y = thrust_voltage(w_y, p.deadzone_y, p.reverse_thrust_y)
        return self.b_pp * w_p + self.b_py * w_y, self.b_yp * w_p + self.b_yy * w_y

    def sticks(self, state: State, previous_rates: tuple[float, float]) -> tuple[float, float]:
        """The rates (theta', psi') of ``state`` after the static-friction check: an axis
        with stiction that is slower than its omega_c, or whose rate changed sign since
        ``previous_rates``, is put at rest (rate 0) if the other torques on it at rest are
        within +-Fs. (The yaw check takes pitch's rate as it is after pitch's check.)"""
        p = self.params
        theta, _psi, theta_dot, psi_dot, w_p, w_y = state
        tau_p, tau_y = self.torques(w_p, w_y)
        # At rest the smooth Coulomb term is 0 and the static one holds the axis when its
        # other torques are within +-Fs: then, and only then, its acceleration is exactly 0.
        if p.Fs_pitch > 0.0 and (abs(theta_dot) < p.omega_c_pitch or theta_dot * previous_rates[0] <= 0.0):
            if self._accelerations(theta, 0.0, psi_dot, tau_p, tau_y)[0] == 0.0:
                theta_dot = 0.0
        if p.Fs_yaw > 0.0 and (abs(psi_dot) < p.omega_c_yaw or psi_dot * previous_rates[1] <= 0.0):
            if self._accelerations(theta, theta_dot, 0.0, tau_p, tau_y)[1] == 0.0:
                psi_dot = 0.0
        return theta_dot, psi_dot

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
        fc_pitch, omega_c_pitch, rest = p.Fc_pitch, p.omega_c_pitch, p.theta_rest
        fs_pitch, fs_yaw = p.Fs_pitch, p.Fs_yaw
        b_pp, b_py, b_yp, b_yy = self.b_pp, self.b_py, self.b_yp, self.b_yy
        linear_thrust = self.linear_thrust
        dz_p, dz_y, rev_p, rev_y = p.deadzone_p, p.deadzone_y, p.reverse_thrust_p, p.reverse_thrust_y

        def accelerations(theta, theta_dot, psi_dot, tau_p, tau_y):
            sin_theta = sin(theta)
            cos_theta = cos(theta)
            c_sc = coupling * sin_theta * cos_theta
            gravity = gravity_torque * cos_theta + k_sp * (sin_theta if rest == 0.0
                                                            else sin(theta - rest))
            pitch_torque = tau_p - c_sc * psi_dot * psi_dot - d_p * theta_dot - gravity
            yaw_torque = tau_y + 2.0 * c_sc * psi_dot * theta_dot - d_y * psi_dot
            # At rest with stiction, an axis stays while its torques are within +-Fs.
            if fs_pitch > 0.0 and theta_dot == 0.0 and abs(pitch_torque) <= fs_pitch:
                pitch_torque = 0.0
            elif fc_pitch > 0.0:
                pitch_torque -= fc_pitch * tanh(theta_dot / omega_c_pitch)
            if fs_yaw > 0.0 and psi_dot == 0.0 and abs(yaw_torque) <= fs_yaw:
                yaw_torque = 0.0
            elif fc_yaw > 0.0:
                yaw_torque -= fc_yaw * tanh(psi_dot / omega_c_yaw)
            yaw_inertia = j_y + coupling * cos_theta * cos_theta
            return pitch_torque / pitch_inertia, yaw_torque / yaw_inertia

        def rates(theta, _psi, theta_dot, psi_dot, w_p, w_y, u_p, u_y):
            if tau_rotor > 0.0:
                dw_p = (u_p - w_p) / tau_rotor
                dw_y = (u_y - w_y) / tau_rotor
            else:
                w_p, w_y, dw_p, dw_y = u_p, u_y, 0.0, 0.0
            if not linear_thrust:
                w_p = thrust_voltage(w_p, dz_p, rev_p)
                w_y = thrust_voltage(w_y, dz_y, rev_y)
            theta_ddot, psi_ddot = accelerations(theta, theta_dot, psi_dot,
                                                 b_pp * w_p + b_py * w_y, b_yp * w_p + b_yy * w_y)
            return theta_dot, psi_dot, theta_ddot, psi_ddot, dw_p, dw_y

        self._accelerations = accelerations
        self.rates = rates
        """rates(theta, psi, theta_dot, psi_dot, w_p, w_y, u_p, u_y): :meth:`derivatives`
        with the state's six values as arguments."""
