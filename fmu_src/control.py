"""The IPBSMC law of the paper (eqs. 10-25) and its sampled-data form.

    e = q - q_d,   s = e' + lambda e + lambda_i * integral(e)                       (10)
    tau = G + (F + C) q' - M (lambda e' + lambda_i e - q_d'') - 1/2 M' s - gamma sigma(s)   (17)
    u = (D_t Lambda)^-1 tau                                                         (25)

sigma(s) = tanh(s/phi) (phi = 1 is eq. 19) or sign(s) (eq. 18). M' = dM/dt =
diag(0, -2 k sin(theta) cos(theta) theta'), k = m_h l_cm^2 + Jy_pitch (the part of the yaw
inertia that turns with pitch, :mod:`fmu_src.dynamics`); ``passivity_term = False`` drops
-1/2 M' s (the ablation that shows what the term does). The model inside the law is the
controller's own :class:`PlantParameters`, so a plant/controller mismatch can be studied.

Sampled, the error integral advances by forward Euler with conditional-integration
anti-windup (:func:`integrate_unless_saturated`, the rule of every controller of the project
that integrates) and starts on the sliding surface, s(0) = 0, or at 0
(:class:`IPBSMCController`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .dynamics import Aero2Dynamics, saturate
from .exceptions import ParameterError
from .parameters import PlantParameters

SINGULAR_DETERMINANT = 1e-12
"""|det Lambda| below which eq. 25 is refused, (N/V)^2."""


@dataclass(frozen=True)
class IPBSMCGains:
    """Gains of the law.

    Attributes
    ----------
    lambda_theta, lambda_psi : float
        Proportional weight of the sliding surface, 1/s.
    lambda_i_theta, lambda_i_psi : float
        Integral weight of the sliding surface, 1/s^2.
    gamma_theta, gamma_psi : float
        Robustness (switching) gain, N*m.
    phi : float
        Boundary-layer width of tanh(s/phi), rad/s.
    use_sign : bool
        Use sign(s) (eq. 18) instead of tanh(s/phi) (eq. 19).
    passivity_term : bool
        Keep the passivity term -1/2 M' s of eq. 17 (False: the law without it).

    The defaults are the project's choice (the paper gives none): on the sliding surface
    e'' + lambda e' + lambda_i e = 0 has poles at -1 and -2 1/s; gamma = 0.004 N*m is a
    third of the Aero 2's pitch torque at 24 V, and phi = 0.05 rad/s keeps tanh smooth.
    """

    lambda_theta: float = 3.0
    lambda_psi: float = 3.0
    lambda_i_theta: float = 2.0
    lambda_i_psi: float = 2.0
    gamma_theta: float = 0.004
    gamma_psi: float = 0.004
    phi: float = 0.05
    use_sign: bool = False
    passivity_term: bool = True

    def __post_init__(self) -> None:
        for name in ("lambda_theta", "lambda_psi", "lambda_i_theta", "lambda_i_psi",
                     "gamma_theta", "gamma_psi"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"gain {name} = {value!r} is invalid: must be >= 0")
        if not (math.isfinite(self.phi) and self.phi > 0):
            raise ParameterError(f"gain phi = {self.phi!r} is invalid: must be > 0")


GAIN_NAMES = ("lambda_theta", "lambda_psi", "lambda_i_theta", "lambda_i_psi",
              "gamma_theta", "gamma_psi", "phi", "use_sign", "passivity_term")
INTEGRAL_INITS = ("surface", "zero")
"""How :class:`IPBSMCController` starts its error integrals: so that s(0) = 0, or at 0."""


class ControlOutput(NamedTuple):
    """One evaluation of the law: limited voltages (V), sliding variables (rad/s), errors (rad),
    and the unlimited voltages the law asked for (V). A named tuple: a controller makes one
    per sample, and a frozen dataclass took 1.9 us of the law's 4.7 (docs/performance.md)."""

    Vp: float
    Vy: float
    s_theta: float
    s_psi: float
    e_theta: float
    e_psi: float
    Vp_demand: float
    Vy_demand: float

    @property
    def saturated(self) -> bool:
        """Whether the limit cut either motor's demand (the limited voltage is not the demand)."""
        return self.Vp != self.Vp_demand or self.Vy != self.Vy_demand


def tracking_errors(measured: tuple[float, float, float, float],
                    reference_theta: tuple[float, float, float],
                    reference_psi: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """(e_theta, e_psi) rad and (e_theta', e_psi') rad/s, e = q - r: the errors every
    controller acts on, the rates taken from the rate inputs (not differentiated)."""
    return (measured[0] - reference_theta[0], measured[1] - reference_psi[0],
            measured[2] - reference_theta[1], measured[3] - reference_psi[1])


def integrate_unless_saturated(integrals: tuple[float, ...], rates: tuple[float, ...],
                               h: float, out: ControlOutput) -> tuple[float, ...]:
    """The integrals after a step of ``h`` s, with conditional-integration anti-windup.

    Every controller that integrates (IPBSMC, and the PID and the LQR of
    :mod:`fmu_src.baselines`) advances its integrals by this one rule: forward Euler,
    ``integral + h * rate``, in a step whose demanded voltages are both within +-V_max;
    in a step where the law's demand of either motor exceeded V_max (``out.saturated``)
    every integral is held. Both axes are held together: the decoupling (D_t Lambda)^-1
    gives each motor a share of both axes' torques, so with one motor saturated neither
    axis gets the torque its law asked for.

    Parameters
    ----------
    integrals : tuple of float
        The integrals at the start of the step (their unit: that of ``rates`` times s).
    rates : tuple of float
        Their derivatives at the start of the step.
    h : float
        Step, s.
    out : ControlOutput
        The law's output at the start of the step.
    """
    if out.saturated:
        return tuple(integrals)
    return tuple([i + h * rate for i, rate in zip(integrals, rates)])


def voltage_of_torque(model: PlantParameters) -> tuple[float, float, float, float]:
    """(D_t Lambda)^-1 as (pp, py, yp, yy), V/(N*m): the voltages that give a torque pair.

    Raises
    ------
    ParameterError
        If Lambda is singular.
    """
    det = model.thrust_determinant
    if abs(det) < SINGULAR_DETERMINANT:
        raise ParameterError(
            f"thrust matrix Lambda is singular: Kpp*Kyy - Kpy*Kyp = {det:.3g}, "
            "eq. 25 needs its inverse")
    scale = 1.0 / (model.D_t * det)
    return model.Kyy * scale, -model.Kpy * scale, -model.Kyp * scale, model.Kpp * scale


class IPBSMCLaw:
    """Evaluate eq. 25 for one measurement.

    Parameters
    ----------
    model : PlantParameters
        The controller's model of the plant.
    gains : IPBSMCGains
        The law's gains.

    Raises
    ------
    ParameterError
        If Lambda is singular (eq. 25 needs its inverse).
    """

    PASSIVITY = 1.0
    """Weight of the passivity term -1/2 M' s (1: the paper's law; conventional SMC: 0)."""

    def __init__(self, model: PlantParameters, gains: IPBSMCGains) -> None:
        self.model = model
        self.gains = gains
        self.passivity = self.PASSIVITY if gains.passivity_term else 0.0
        """The weight this law gives -1/2 M' s."""
        self.dynamics = Aero2Dynamics(model)
        self._inv = voltage_of_torque(model)

    def switching(self, s_theta: float, s_psi: float) -> tuple[float, float]:
        """sigma(s) of both axes: tanh(s/phi), or sign(s) with ``use_sign``. One call for
        both: the law runs at every sample, and a Python call costs more than a tanh."""
        if self.gains.use_sign:
            return _sign(s_theta), _sign(s_psi)
        phi = self.gains.phi
        return math.tanh(s_theta / phi), math.tanh(s_psi / phi)

    def torques(self, theta: float, theta_dot: float, psi_dot: float,
                e_theta: float, e_psi: float, e_theta_dot: float, e_psi_dot: float,
                theta_ref_ddot: float, psi_ref_ddot: float,
                s_theta: float, s_psi: float) -> tuple[float, float]:
        """The torques of eq. 17, N*m."""
        m, k, d = self.model, self.gains, self.dynamics
        sin_theta, cos_theta = math.sin(theta), math.cos(theta)
        c_sc = d.coupling_inertia * sin_theta * cos_theta
        m_pitch, m_yaw = d.inertia(theta)
        m_yaw_dot = -2.0 * c_sc * theta_dot
        gravity = d.gravity(theta, sin_theta, cos_theta)
        sigma_theta, sigma_psi = self.switching(s_theta, s_psi)
        tau_p = (gravity + m.Dp * theta_dot + c_sc * psi_dot * psi_dot
                 - m_pitch * (k.lambda_theta * e_theta_dot + k.lambda_i_theta * e_theta
                              - theta_ref_ddot)
                 - k.gamma_theta * sigma_theta)
        tau_y = (m.Dy * psi_dot - 2.0 * c_sc * psi_dot * theta_dot
                 - m_yaw * (k.lambda_psi * e_psi_dot + k.lambda_i_psi * e_psi - psi_ref_ddot)
                 - self.passivity * 0.5 * m_yaw_dot * s_psi
                 - k.gamma_psi * sigma_psi)
        return tau_p, tau_y

    def terms(self, theta: float, theta_dot: float, psi_dot: float,
              e_theta: float, e_psi: float, e_theta_dot: float, e_psi_dot: float,
              theta_ref_ddot: float, psi_ref_ddot: float,
              s_theta: float, s_psi: float) -> dict[str, tuple[float, float]]:
        """The torques of eq. 17 term by term, (pitch, yaw) N*m each, for studies of what
        each term contributes (their sum is :meth:`torques`, which the law runs: this
        breakdown is for analysis, off the step's path):

        ``gravity`` G, ``damping`` F q', ``coriolis`` C q', ``inertial``
        -M (lambda e' + lambda_i e - q_d''), ``passivity`` -1/2 M' s (weighted as the law
        weighs it), ``switching`` -gamma sigma(s)."""
        m, k, d = self.model, self.gains, self.dynamics
        sin_theta, cos_theta = math.sin(theta), math.cos(theta)
        c_sc = d.coupling_inertia * sin_theta * cos_theta
        m_pitch, m_yaw = d.inertia(theta)
        sigma_theta, sigma_psi = self.switching(s_theta, s_psi)
        return {
            "gravity": (d.gravity(theta, sin_theta, cos_theta), 0.0),
            "damping": (m.Dp * theta_dot, m.Dy * psi_dot),
            "coriolis": (c_sc * psi_dot * psi_dot, -2.0 * c_sc * psi_dot * theta_dot),
            "inertial": (-m_pitch * (k.lambda_theta * e_theta_dot + k.lambda_i_theta * e_theta
                                     - theta_ref_ddot),
                         -m_yaw * (k.lambda_psi * e_psi_dot + k.lambda_i_psi * e_psi - psi_ref_ddot)),
            "passivity": (0.0, -self.passivity * 0.5 * (-2.0 * c_sc * theta_dot) * s_psi),
            "switching": (-k.gamma_theta * sigma_theta, -k.gamma_psi * sigma_psi),
        }

    def lyapunov(self, theta: float, s_theta: float, s_psi: float) -> tuple[float, float]:
        """(V, rate): V = 1/2 s^T M(theta) s of the law's model (J) and the rate the law
        gives it with a perfect model and no limit, -sum gamma_i s_i sigma(s_i) (W; the
        identity of eqs. 14-20, docs/model.md). A measured V' above that rate shows where
        the model, the estimator or the lag break the reaching condition."""
        m_pitch, m_yaw = self.dynamics.inertia(theta)
        k = self.gains
        sigma_theta, sigma_psi = self.switching(s_theta, s_psi)
        value = 0.5 * (m_pitch * s_theta * s_theta + m_yaw * s_psi * s_psi)
        rate = -(k.gamma_theta * s_theta * sigma_theta + k.gamma_psi * s_psi * sigma_psi)
        return value, rate

    def evaluate(self, measured: tuple[float, float, float, float],
                 reference_theta: tuple[float, float, float],
                 reference_psi: tuple[float, float, float],
                 e_int_theta: float, e_int_psi: float) -> ControlOutput:
        """The law at one instant.

        Parameters
        ----------
        measured : tuple
            (theta rad, psi rad, theta_dot rad/s, psi_dot rad/s).
        reference_theta, reference_psi : tuple
            (r rad, r' rad/s, r'' rad/s^2) per axis.
        e_int_theta, e_int_psi : float
            Integral of the error so far, rad*s.
        """
        theta, _psi, theta_dot, psi_dot = measured
        e_theta, e_psi, e_theta_dot, e_psi_dot = tracking_errors(measured, reference_theta,
                                                                 reference_psi)
        k = self.gains
        s_theta = e_theta_dot + k.lambda_theta * e_theta + k.lambda_i_theta * e_int_theta
        s_psi = e_psi_dot + k.lambda_psi * e_psi + k.lambda_i_psi * e_int_psi
        tau_p, tau_y = self.torques(theta, theta_dot, psi_dot, e_theta, e_psi,
                                    e_theta_dot, e_psi_dot, reference_theta[2],
                                    reference_psi[2], s_theta, s_psi)
        i_pp, i_py, i_yp, i_yy = self._inv
        vp = i_pp * tau_p + i_py * tau_y
        vy = i_yp * tau_p + i_yy * tau_y
        v_max = self.model.V_max
        return ControlOutput(saturate(vp, v_max), saturate(vy, v_max),
                             s_theta, s_psi, e_theta, e_psi, vp, vy)


class IPBSMCController:
    """The law as a sampled-data controller, the way the controller FMU runs it.

    At each sample the law is evaluated from the measurement and the integral so far, the
    voltages are held for the step, and the integral advances by ``h * e`` (forward Euler,
    like a discrete-time integrator in the paper's Simulink diagram), or is held in a step
    whose demand saturated (:func:`integrate_unless_saturated`, conditional integration).

    Parameters
    ----------
    law : IPBSMCLaw
        The law.
    integral_init : str
        How the error integrals start (:meth:`initial_state`): ``"surface"`` (default), so
        that s(0) = 0, or ``"zero"``.

    Raises
    ------
    ParameterError
        If ``integral_init`` is not one of :data:`INTEGRAL_INITS`.
    """

    def __init__(self, law: IPBSMCLaw, integral_init: str = "surface") -> None:
        if integral_init not in INTEGRAL_INITS:
            raise ParameterError(f"integral_init = {integral_init!r} is invalid: must be "
                                 + " or ".join(repr(c) for c in INTEGRAL_INITS))
        self.law = law
        self.integral_init = integral_init

    def initial_state(self, measured: tuple[float, float, float, float],
                      reference_theta: tuple[float, float, float],
                      reference_psi: tuple[float, float, float]) -> tuple[float, float]:
        """The error integrals (rad*s) at the first sample.

        ``"surface"``: per axis e_int(0) = -(e'(0) + lambda e(0)) / lambda_i, so that
        s(0) = 0: integral sliding mode's premise, no reaching phase, the motion is on the
        surface from the start (the paper's reading). On an axis with lambda_i = 0 the
        integral cannot place s: it starts at 0 and s(0) = e'(0) + lambda e(0) there.
        ``"zero"``: both start at 0, s(0) = e'(0) + lambda e(0), and the reaching phase
        shows.
        """
        if self.integral_init == "zero":
            return (0.0, 0.0)
        e_theta, e_psi, e_theta_dot, e_psi_dot = tracking_errors(measured, reference_theta,
                                                                 reference_psi)
        k = self.law.gains
        return (_on_surface(e_theta_dot + k.lambda_theta * e_theta, k.lambda_i_theta),
                _on_surface(e_psi_dot + k.lambda_psi * e_psi, k.lambda_i_psi))

    def step(self, measured: tuple[float, float, float, float],
             reference_theta: tuple[float, float, float],
             reference_psi: tuple[float, float, float],
             e_int: tuple[float, float], h: float) -> tuple[ControlOutput, tuple[float, float]]:
        """Evaluate the law at the start of a step of ``h`` s; return it and the next integral."""
        out = self.law.evaluate(measured, reference_theta, reference_psi, e_int[0], e_int[1])
        return out, integrate_unless_saturated(e_int, (out.e_theta, out.e_psi), h, out)


def _sign(s: float) -> float:
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


def _on_surface(s_without_integral: float, lambda_i: float) -> float:
    """The integral (rad*s) that makes s = 0 on one axis, or 0 if lambda_i = 0."""
    return -s_without_integral / lambda_i if lambda_i > 0.0 else 0.0
