"""Baseline controllers to compare IPBSMC with, on the same model and the same interface.

All three decouple through the model's (D_t Lambda)^-1 and add the feed-forward of the
model's gravity and stiffness, G(r) = m_h g l_cm cos(r_theta) + K_sp sin(r_theta), as a
practitioner would; they differ in the feedback:

- :class:`PIDController`: per axis, torque = G(r) - (Kp e + I + Kd d), with d a first-order
  filtered derivative of e (cut-off N rad/s) and I the integral term with back-calculation
  anti-windup, I' = Ki e + (tau_cmd - tau_sat) / T_t.
- :class:`LQRController`: state feedback on the model linearised about level flight, with
  the error integrals as extra states; K from the continuous algebraic Riccati equation,
  computed once from the controller's model (scipy, imported when built).
- :class:`SMCController`: conventional sliding mode, s = e' + lambda e (no integral term, no
  passivity term -1/2 M' s), the equivalent control of the model plus gamma sign(s) or
  gamma tanh(s/phi).

Every controller has the step of :class:`fmu_src.control.IPBSMCController`:
``step(measured, reference_theta, reference_psi, state, h) -> (ControlOutput, state)``, its
state a tuple of floats (the FMUs register it, so FMU states save and restore it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .control import ControlOutput, IPBSMCGains, IPBSMCLaw, voltage_of_torque
from .dynamics import Aero2Dynamics, saturate
from .exceptions import ParameterError
from .parameters import PlantParameters


REPORTED_SURFACE_SLOPE = 3.0
"""1/s. PID and LQR have no sliding surface; they report s = e' + 3 e (IPBSMC's default
surface without its integral) on the outputs s_theta, s_psi, so that every controller FMU
has the same outputs. Their laws do not use it."""


def _reported_surface(measured, reference_theta, reference_psi) -> tuple[float, float]:
    return ((measured[2] - reference_theta[1]) + REPORTED_SURFACE_SLOPE * (measured[0] - reference_theta[0]),
            (measured[3] - reference_psi[1]) + REPORTED_SURFACE_SLOPE * (measured[1] - reference_psi[0]))


def _check(gains: object, positive: tuple[str, ...] = ()) -> None:
    for name, value in vars(gains).items():
        if isinstance(value, bool):
            continue
        if not (math.isfinite(value) and value >= 0):
            raise ParameterError(f"gain {name} = {value!r} is invalid: must be >= 0")
        if name in positive and not value > 0:
            raise ParameterError(f"gain {name} = {value!r} is invalid: must be > 0")


class _Decoupled:
    """Torques to limited voltages, and the gravity/stiffness feed-forward, of a model."""

    def __init__(self, model: PlantParameters) -> None:
        self.model = model
        self.dynamics = Aero2Dynamics(model)
        self.inverse = voltage_of_torque(model)

    def feedforward(self, theta_ref: float) -> float:
        """G(r), N*m: the pitch torque that holds theta at theta_ref."""
        return (self.dynamics.gravity_torque * math.cos(theta_ref)
                + self.model.K_sp * math.sin(theta_ref))

    def voltages(self, tau_p: float, tau_y: float) -> tuple[float, float, float, float]:
        """(Vp, Vy) limited, then (Vp, Vy) asked for, V."""
        i_pp, i_py, i_yp, i_yy = self.inverse
        vp, vy = i_pp * tau_p + i_py * tau_y, i_yp * tau_p + i_yy * tau_y
        v_max = self.model.V_max
        return saturate(vp, v_max), saturate(vy, v_max), vp, vy

    def torques_of(self, vp: float, vy: float) -> tuple[float, float]:
        """What voltages (V) give as torques, N*m."""
        return self.dynamics.torques(vp, vy)


# --- PID -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class PIDGains:
    """Per-axis PID gains on torque, and the filter and anti-windup constants.

    Defaults: each decoupled axis, J q'' = -(D + Kd) q' - (K + Kp) q - Ki int q, gets the
    poles (s + 2)^2 (s + 0.2) on the aero2 set: Kd = 4.2 J - D, Kp = 4.8 J - K, Ki = 0.8 J
    (pitch J = 0.0232, D = 0.00199, K = K_sp = 0.00744; yaw J = 0.0238, D = 0.00192, K = 0):
    the speed of IPBSMC's default surface (poles -1, -2) with the integral a decade slower.
    """

    kp_theta: float = 0.104     # N*m/rad
    ki_theta: float = 0.0186    # N*m/(rad*s)
    kd_theta: float = 0.0955    # N*m*s/rad
    kp_psi: float = 0.114
    ki_psi: float = 0.0190
    kd_psi: float = 0.0980
    derivative_cutoff: float = 50.0   # rad/s, N of the derivative filter
    tracking_time: float = 0.5        # s, T_t of the back-calculation anti-windup

    def __post_init__(self) -> None:
        _check(self, positive=("derivative_cutoff", "tracking_time"))


PID_GAIN_NAMES = tuple(PIDGains.__dataclass_fields__)
PID_STATE = ("i_theta", "i_psi", "ef_theta", "ef_psi")
"""Integral terms (N*m) and filtered errors (rad) of the PID."""


class PIDController(_Decoupled):
    """Per-axis PID through the decoupling, with feed-forward and anti-windup.

    Sign convention: e = q - q_ref; the feedback torque is -(Kp e + I + Kd d) with
    d = N (e - e_f) the filtered derivative (e_f' = N (e - e_f), discretised exactly over h)
    and I' = Ki e + (tau_cmd - tau_sat) / T_t, where tau_sat is the torque the limited
    voltages give: while a motor is saturated the integral is pulled back instead of
    winding up.
    """

    def __init__(self, model: PlantParameters, gains: PIDGains) -> None:
        super().__init__(model)
        self.gains = gains

    def initial_state(self, measured, reference_theta, reference_psi) -> tuple[float, ...]:
        """No integral yet; the derivative filter starts at the first error (no kick)."""
        return (0.0, 0.0, measured[0] - reference_theta[0], measured[1] - reference_psi[0])

    def step(self, measured, reference_theta, reference_psi, state, h):
        g = self.gains
        i_theta, i_psi, ef_theta, ef_psi = state
        e_theta = measured[0] - reference_theta[0]
        e_psi = measured[1] - reference_psi[0]
        n = g.derivative_cutoff
        d_theta, d_psi = n * (e_theta - ef_theta), n * (e_psi - ef_psi)
        tau_p = self.feedforward(reference_theta[0]) - (g.kp_theta * e_theta + i_theta + g.kd_theta * d_theta)
        tau_y = -(g.kp_psi * e_psi + i_psi + g.kd_psi * d_psi)
        vp, vy, vp_ask, vy_ask = self.voltages(tau_p, tau_y)
        sat_p, sat_y = self.torques_of(vp, vy)
        # Back-calculation: the shortfall of torque drives the integral back (tau_cmd -
        # tau_sat has the sign of the windup, and the integral enters with a minus).
        i_theta += h * (g.ki_theta * e_theta + (tau_p - sat_p) / g.tracking_time)
        i_psi += h * (g.ki_psi * e_psi + (tau_y - sat_y) / g.tracking_time)
        blend = 1.0 - math.exp(-n * h)
        ef_theta += blend * (e_theta - ef_theta)
        ef_psi += blend * (e_psi - ef_psi)
        out = ControlOutput(vp, vy, *_reported_surface(measured, reference_theta, reference_psi),
                            e_theta, e_psi, vp_ask, vy_ask)
        return out, (i_theta, i_psi, ef_theta, ef_psi)


# --- LQR -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class LQRWeights:
    """Diagonal weights of the LQR cost, integral of x' Q x + u' R u dt, with
    x = (e_theta, e_psi, e_theta', e_psi', int e_theta, int e_psi) and u the voltages.

    Defaults: an error of 0.05 rad (the paper's band) costs as much as 2 V (Bryson's rule:
    1/0.05^2 = 400 against 1/2^2 = 0.25, i.e. 1600 relative to r = 1), rates of 0.5 rad/s and
    integrals of 0.05 rad*s likewise.
    """

    q_theta: float = 400.0        # 1/rad^2
    q_psi: float = 400.0
    q_theta_dot: float = 4.0      # s^2/rad^2
    q_psi_dot: float = 4.0
    q_int_theta: float = 400.0    # 1/(rad*s)^2
    q_int_psi: float = 400.0
    r: float = 0.25               # 1/V^2, both motors

    def __post_init__(self) -> None:
        _check(self, positive=("r",))


LQR_GAIN_NAMES = tuple(LQRWeights.__dataclass_fields__)
LQR_STATE = ("e_int_theta", "e_int_psi")


def linearised_model(model: PlantParameters) -> tuple[list[list[float]], list[list[float]]]:
    """(A, B) of the error dynamics about level flight (theta = 0, no yaw rate), states as in
    :class:`LQRWeights`, inputs the two motor voltages (V)."""
    d = Aero2Dynamics(model)
    jp, jy = d.inertia(0.0)
    a = [[0.0] * 6 for _ in range(6)]
    a[0][2] = a[1][3] = 1.0
    a[2][0] = -model.K_sp / jp
    a[2][2] = -model.Dp / jp
    a[3][3] = -model.Dy / jy
    a[4][0] = a[5][1] = 1.0
    b = [[0.0, 0.0] for _ in range(6)]
    b[2] = [d.b_pp / jp, d.b_py / jp]
    b[3] = [d.b_yp / jy, d.b_yy / jy]
    return a, b


def lqr_gain(model: PlantParameters, weights: LQRWeights) -> list[list[float]]:
    """K (2 x 6, V per state unit) of u = -K x, from scipy.linalg.solve_continuous_are.

    Raises
    ------
    ParameterError
        If the Riccati equation has no stabilising solution for this model and weights.
    """
    import numpy as np
    from scipy.linalg import solve_continuous_are

    a, b = (np.array(m) for m in linearised_model(model))
    w = weights
    q = np.diag([w.q_theta, w.q_psi, w.q_theta_dot, w.q_psi_dot, w.q_int_theta, w.q_int_psi])
    r = np.eye(2) * w.r
    try:
        p = solve_continuous_are(a, b, q, r)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ParameterError(f"LQR: no stabilising Riccati solution for these weights ({exc})") from None
    k = np.linalg.solve(r, b.T @ p)
    if not np.all(np.isfinite(k)) or np.max(np.linalg.eigvals(a - b @ k).real) >= 0:
        raise ParameterError("LQR: the closed loop of these weights is not stable")
    return k.tolist()


class LQRController(_Decoupled):
    """u = u_ff - K x: the feed-forward voltages of the model along the reference
    ((D_t Lambda)^-1 (M r'' + F r' + G(r))) and LQR feedback on the error state; the
    integrals advance by h e (forward Euler) like IPBSMC's."""

    def __init__(self, model: PlantParameters, weights: LQRWeights) -> None:
        super().__init__(model)
        self.weights = weights
        self.gain = lqr_gain(model, weights)

    def initial_state(self, measured, reference_theta, reference_psi) -> tuple[float, ...]:
        return (0.0, 0.0)

    def step(self, measured, reference_theta, reference_psi, state, h):
        m = self.model
        jp, jy = self.dynamics.inertia(reference_theta[0])
        tau_p = jp * reference_theta[2] + m.Dp * reference_theta[1] + self.feedforward(reference_theta[0])
        tau_y = jy * reference_psi[2] + m.Dy * reference_psi[1]
        i_pp, i_py, i_yp, i_yy = self.inverse
        ff_p, ff_y = i_pp * tau_p + i_py * tau_y, i_yp * tau_p + i_yy * tau_y
        e_theta, e_psi = measured[0] - reference_theta[0], measured[1] - reference_psi[0]
        x = (e_theta, e_psi, measured[2] - reference_theta[1], measured[3] - reference_psi[1],
             state[0], state[1])
        k_p, k_y = self.gain
        vp_ask = ff_p - sum(k * v for k, v in zip(k_p, x))
        vy_ask = ff_y - sum(k * v for k, v in zip(k_y, x))
        v_max = m.V_max
        out = ControlOutput(saturate(vp_ask, v_max), saturate(vy_ask, v_max),
                            *_reported_surface(measured, reference_theta, reference_psi),
                            e_theta, e_psi, vp_ask, vy_ask)
        return out, (state[0] + h * e_theta, state[1] + h * e_psi)


# --- SMC -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SMCGains:
    """Conventional SMC gains: the IPBSMC defaults without the integral weight."""

    lambda_theta: float = 3.0     # 1/s
    lambda_psi: float = 3.0
    gamma_theta: float = 0.004    # N*m
    gamma_psi: float = 0.004
    phi: float = 0.05             # rad/s, boundary layer of tanh(s/phi)
    use_sign: bool = False

    def __post_init__(self) -> None:
        _check(self, positive=("phi",))


SMC_GAIN_NAMES = tuple(SMCGains.__dataclass_fields__)


class _SMCLaw(IPBSMCLaw):
    PASSIVITY = 0.0


class SMCController:
    """s = e' + lambda e; the law of eq. 17 with lambda_i = 0 and without -1/2 M' s."""

    def __init__(self, model: PlantParameters, gains: SMCGains) -> None:
        self.law = _SMCLaw(model, IPBSMCGains(gains.lambda_theta, gains.lambda_psi, 0.0, 0.0,
                                              gains.gamma_theta, gains.gamma_psi, gains.phi,
                                              gains.use_sign))

    def initial_state(self, measured, reference_theta, reference_psi) -> tuple[float, ...]:
        return ()

    def step(self, measured, reference_theta, reference_psi, state, h):
        return self.law.evaluate(measured, reference_theta, reference_psi, 0.0, 0.0), ()
