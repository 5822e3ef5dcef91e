"""Baseline controllers to compare IPBSMC with, on the same model and the same interface.

Every controller takes the same inputs (the measured angles and rates, the reference and its
first two derivatives) and acts on the same errors e = q - r and e' = q' - r', the rate
taken from its rate inputs, never differentiated inside the controller
(:func:`fmu_src.control.tracking_errors`). The three baselines decouple through the model's
(D_t Lambda)^-1; they differ in the feedback:

- :class:`PIDController`: per axis, torque = tau_ff - (Kp e + I + Kd e'), I the integral
  term, I' = Ki e.
- :class:`LQRController`: state feedback on the model linearised about level flight, with
  the error integrals as extra states; K from the continuous algebraic Riccati equation,
  computed once from the controller's model (scipy, imported when built).
- :class:`SMCController`: conventional sliding mode, s = e' + lambda e (no integral term, no
  passivity term -1/2 M' s), the equivalent control of the model plus gamma sign(s) or
  gamma tanh(s/phi).

Reference feed-forward. IPBSMC and SMC contain the model's equivalent control, which on the
reference (e = e' = 0) is the model's inverse dynamics along it. The PID and the LQR get the
same through their ``reference_feedforward`` option (default on), tau_ff =
M(r_theta) r'' + C(r, r') r' + F r' + G(r): with a perfect model and the plant on the
reference, every controller asks for the same voltages. The Coriolis term C(r, r') r' belongs
to it because it is part of that inverse dynamics (it is what the equivalent control cancels
at e = 0); it is zero on the aero2 sets (m_h l_cm^2 = 0). Off, tau_ff = G(r) =
[m_h g l_cm cos r_theta + K_sp sin(r_theta - theta_rest), 0], the gravity and stiffness
alone.

Anti-windup, one method for every controller that integrates (IPBSMC's error integral, the
LQR's error integrals, the PID's integral term): conditional integration
(:func:`fmu_src.control.integrate_unless_saturated`). In a step where the law's demanded
voltage of either motor exceeded V_max, so that the limited voltage differs from the demand,
every integral of the controller is held; otherwise it advances by forward Euler, h times its
rate (h e, or h Ki e for the PID). Chosen over back-calculation because it is the same rule
whatever the integral's unit and place in the law (rad*s inside IPBSMC's sliding variable and
the LQR's state, N*m for the PID) and needs no constant of its own: back-calculation's
tracking time would be one more gain, tuned for some controllers and not for others.

Every controller has the step of :class:`fmu_src.control.IPBSMCController`:
``step(measured, reference_theta, reference_psi, state, h) -> (ControlOutput, state)``, its
state a tuple of floats (the FMUs register it, so FMU states save and restore it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .control import (ControlOutput, IPBSMCGains, IPBSMCLaw, integrate_unless_saturated,
                      tracking_errors, voltage_of_torque)
from .dynamics import Aero2Dynamics, saturate
from .exceptions import ParameterError
from .parameters import PlantParameters


REPORTED_SURFACE_SLOPE = 3.0
"""1/s. PID and LQR have no sliding surface; they report s = e' + 3 e (IPBSMC's default
surface without its integral) on the outputs s_theta, s_psi, so that every controller FMU
has the same outputs. Their laws do not use it."""

Errors = tuple[float, float, float, float]
"""(e_theta, e_psi) rad, (e_theta', e_psi') rad/s: :func:`fmu_src.control.tracking_errors`."""


def _check(gains: object, positive: tuple[str, ...] = ()) -> None:
    for name, value in vars(gains).items():
        if isinstance(value, bool):
            continue
        if not (math.isfinite(value) and value >= 0):
            raise ParameterError(f"gain {name} = {value!r} is invalid: must be >= 0")
        if name in positive and not value > 0:
            raise ParameterError(f"gain {name} = {value!r} is invalid: must be > 0")


class _Decoupled:
    """The feed-forward along the reference and the decoupling (torques to voltages) of a
    model."""

    def __init__(self, model: PlantParameters) -> None:
        self.model = model
        self.dynamics = Aero2Dynamics(model)
        self.inverse = voltage_of_torque(model)

    def feedforward(self, reference_theta: tuple[float, float, float],
                    reference_psi: tuple[float, float, float],
                    motion: bool) -> tuple[float, float]:
        """Feed-forward torques along the reference, N*m.

        G(r), the torque that holds theta at r_theta; with ``motion`` also the torque of the
        reference's motion, M(r_theta) r'' + C(r, r') r' + F r', so that the sum is the
        model's inverse dynamics along r (C as in :mod:`fmu_src.dynamics`).
        """
        r_theta, r_theta_dot, r_theta_ddot = reference_theta
        sin_r, cos_r = math.sin(r_theta), math.cos(r_theta)
        gravity = self.dynamics.gravity(r_theta, sin_r, cos_r)
        if not motion:
            return gravity, 0.0
        m, d = self.model, self.dynamics
        _, r_psi_dot, r_psi_ddot = reference_psi
        c_sc = d.coupling_inertia * sin_r * cos_r
        m_pitch, m_yaw = d.inertia(r_theta)
        return (m_pitch * r_theta_ddot + c_sc * r_psi_dot * r_psi_dot + m.Dp * r_theta_dot + gravity,
                m_yaw * r_psi_ddot - 2.0 * c_sc * r_psi_dot * r_theta_dot + m.Dy * r_psi_dot)

    def demand(self, tau_p: float, tau_y: float) -> tuple[float, float]:
        """(Vp, Vy), V, that give the torques ``tau_p``, ``tau_y`` (N*m), unlimited."""
        i_pp, i_py, i_yp, i_yy = self.inverse
        return i_pp * tau_p + i_py * tau_y, i_yp * tau_p + i_yy * tau_y

    def output(self, vp: float, vy: float, errors: Errors) -> ControlOutput:
        """The output of demanded voltages ``vp``, ``vy`` (V): limited to +-V_max, with the
        errors and the reported s = e' + 3 e."""
        e_theta, e_psi, e_theta_dot, e_psi_dot = errors
        v_max = self.model.V_max
        return ControlOutput(saturate(vp, v_max), saturate(vy, v_max),
                             e_theta_dot + REPORTED_SURFACE_SLOPE * e_theta,
                             e_psi_dot + REPORTED_SURFACE_SLOPE * e_psi,
                             e_theta, e_psi, vp, vy)


# --- PID -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class PIDGains:
    """Per-axis PID gains on torque, and the reference feed-forward switch.

    Attributes
    ----------
    kp_theta, kp_psi : float
        Proportional gain, N*m/rad.
    ki_theta, ki_psi : float
        Integral gain, N*m/(rad*s).
    kd_theta, kd_psi : float
        Derivative gain, N*m*s/rad, on the rate error e' = q' - r' of the rate inputs.
    reference_feedforward : bool
        Feed forward M(r_theta) r'' + C(r, r') r' + F r' on top of G(r) (default); false:
        G(r) alone.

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
    reference_feedforward: bool = True

    def __post_init__(self) -> None:
        _check(self)


PID_GAIN_NAMES = tuple(PIDGains.__dataclass_fields__)
PID_STATE = ("i_theta", "i_psi")
"""Integral terms of the PID, N*m."""


class PIDController(_Decoupled):
    """Per-axis PID through the decoupling, with feed-forward and anti-windup.

    Sign convention: e = q - q_ref, e' = q' - q_ref' (the rate inputs); the torque is
    tau_ff - (Kp e + I + Kd e'), tau_ff the feed-forward along the reference (module
    docstring; G(r) alone with ``reference_feedforward`` false). The integral term advances
    by h Ki e (forward Euler) and is held in a step whose demanded voltage of either motor
    exceeded V_max (conditional integration,
    :func:`fmu_src.control.integrate_unless_saturated`).
    """

    def __init__(self, model: PlantParameters, gains: PIDGains) -> None:
        super().__init__(model)
        self.gains = gains

    def initial_state(self, measured, reference_theta, reference_psi) -> tuple[float, float]:
        """No integral yet."""
        return (0.0, 0.0)

    def step(self, measured, reference_theta, reference_psi, state, h):
        g = self.gains
        errors = tracking_errors(measured, reference_theta, reference_psi)
        e_theta, e_psi, e_theta_dot, e_psi_dot = errors
        ff_p, ff_y = self.feedforward(reference_theta, reference_psi, g.reference_feedforward)
        tau_p = ff_p - (g.kp_theta * e_theta + state[0] + g.kd_theta * e_theta_dot)
        tau_y = ff_y - (g.kp_psi * e_psi + state[1] + g.kd_psi * e_psi_dot)
        out = self.output(*self.demand(tau_p, tau_y), errors)
        return out, integrate_unless_saturated(state, (g.ki_theta * e_theta, g.ki_psi * e_psi),
                                               h, out)


# --- LQR -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class LQRWeights:
    """Diagonal weights of the LQR cost, integral of x' Q x + u' R u dt, with
    x = (e_theta, e_psi, e_theta', e_psi', int e_theta, int e_psi) and u the voltages.

    Defaults: an error of 0.05 rad (the paper's band) costs as much as 2 V (Bryson's rule:
    1/0.05^2 = 400 against 1/2^2 = 0.25, i.e. 1600 relative to r = 1), rates of 0.5 rad/s and
    integrals of 0.05 rad*s likewise. ``reference_feedforward`` is not a weight: it feeds
    forward M(r_theta) r'' + C(r, r') r' + F r' on top of G(r) (default); false: G(r) alone.
    """

    q_theta: float = 400.0        # 1/rad^2
    q_psi: float = 400.0
    q_theta_dot: float = 4.0      # s^2/rad^2
    q_psi_dot: float = 4.0
    q_int_theta: float = 400.0    # 1/(rad*s)^2
    q_int_psi: float = 400.0
    r: float = 0.25               # 1/V^2, both motors
    reference_feedforward: bool = True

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
    """u = u_ff - K x: the feed-forward voltages along the reference,
    (D_t Lambda)^-1 tau_ff (module docstring; G(r) alone with ``reference_feedforward``
    false), and LQR feedback on the error state. The integrals advance by h e (forward
    Euler) like IPBSMC's and are held in a step whose demanded voltage of either motor
    exceeded V_max (conditional integration,
    :func:`fmu_src.control.integrate_unless_saturated`)."""

    def __init__(self, model: PlantParameters, weights: LQRWeights) -> None:
        super().__init__(model)
        self.weights = weights
        self.gain = lqr_gain(model, weights)

    def initial_state(self, measured, reference_theta, reference_psi) -> tuple[float, float]:
        """No integral yet."""
        return (0.0, 0.0)

    def step(self, measured, reference_theta, reference_psi, state, h):
        errors = tracking_errors(measured, reference_theta, reference_psi)
        ff_p, ff_y = self.demand(*self.feedforward(reference_theta, reference_psi,
                                                   self.weights.reference_feedforward))
        x = (*errors, *state)
        k_p, k_y = self.gain
        out = self.output(ff_p - sum(k * v for k, v in zip(k_p, x)),
                          ff_y - sum(k * v for k, v in zip(k_y, x)), errors)
        return out, integrate_unless_saturated(state, errors[:2], h, out)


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
