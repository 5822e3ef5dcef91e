"""Velocity estimators for the Aero 2, between the plant (or the device) and any controller.

The Aero 2's board gives encoder angles and rate channels that it derives from the same
encoders in a way it does not document; no signal is the exact rate. Each estimator turns a
:data:`Measurement` into the :data:`Estimate` that the controller gets:

- ``rate_channels``: the angles and the board's rate channels, passed through.
- ``filtered_difference``: backward difference of each angle through a first-order low-pass.
- ``levant``: Levant's first-order robust exact differentiator, implicit Euler (closed form).
- ``kalman``: a steady-state Kalman filter per axis on the model linearised about theta = 0.

Every estimator has ``initial_state(y)`` and ``step(y, u_prev, state, h) -> (estimate,
state)``, its state a flat tuple of floats (``state_names`` names them: an FMU stores them as
locals, so FMU get/set state restores them). ``h = 0`` returns the current estimate (at
initialisation the initial one) and leaves the state unchanged. Every rate starts at the
rate channels' value, the only rate known before a difference exists (0 on an Aero 2 at
rest). Standard library only: the FMUs bundle this module.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from .dynamics import Aero2Dynamics, saturate
from .exceptions import ParameterError
from .linear2 import Matrix2, is_schur_stable, mul, spectral_radius, steady_state_prior, zoh
from .parameters import PlantParameters

Measurement = tuple[float, float, float, float]
"""(theta_enc rad, psi_enc rad, theta_rate rad/s, psi_rate rad/s): encoder angles, rate channels."""
Estimate = tuple[float, float, float, float]
"""(theta rad, psi rad, theta_dot rad/s, psi_dot rad/s): what the controller gets."""
METHODS = ("rate_channels", "filtered_difference", "levant", "kalman")

COUNTS_PITCH = 2880
COUNTS_YAW = 4096
"""Encoder counts per revolution of the Aero 2 (user manual)."""


def quantization_std(counts: int) -> float:
    """Standard deviation, rad, of rounding an angle to ``counts`` per revolution: q/sqrt(12)."""
    return 2.0 * math.pi / counts / math.sqrt(12.0)


@dataclass(frozen=True)
class EstimatorSettings:
    """Parameters of the estimators (the estimator FMU has a parameter of each name).

    Attributes
    ----------
    cutoff_hz : float
        Cut-off of ``filtered_difference``'s low-pass, Hz. 20 Hz: at the loop's poles (1 and
        2 rad/s) and the references' 0.05 Hz it lags by under 1 degree, while an encoder count
        in one 2 ms sample (1.1 rad/s as a raw difference) shows as at most 0.24 rad/s (1 - a
        of it), decaying with an 8 ms time constant.
    levant_L_theta, levant_L_psi : float
        Levant's L, rad/s^2, a bound on |theta''| and |psi''|. From the Aero 2's torque
        authority at +-24 V, D_t (|Kpp| + |Kpy|) 24 / Jp = 0.79 rad/s^2 (0.93 with the
        stiffness's K_sp theta / Jp at 0.45 rad) and D_t (|Kyp| + |Kyy|) 24 / Jy = 1.57
        rad/s^2, rounded up.
    process_std_V : float
        ``kalman``: standard deviation, V, of an unknown voltage on each motor, held over each
        step like the voltages themselves; 0.5 V, the size of the scenarios' disturbance
        (10 % of a few volts). With the default measurement noise it puts the filter's error
        poles at about 4.5 rad/s (pitch) and 7.4 rad/s (yaw), damping 0.71, nearly
        independent of h (both noises are per sample); more trusts the model less.
    measurement_std_theta, measurement_std_psi : float
        ``kalman``: standard deviation of the angle measurement, rad; defaults are the
        encoders' quantization, q/sqrt(12) with q = 2 pi / 2880 (pitch) and 2 pi / 4096 (yaw).
    """

    cutoff_hz: float = 20.0
    levant_L_theta: float = 1.0
    levant_L_psi: float = 2.0
    process_std_V: float = 0.5
    measurement_std_theta: float = quantization_std(COUNTS_PITCH)
    measurement_std_psi: float = quantization_std(COUNTS_YAW)

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                problem = "must be a number"
            elif not math.isfinite(value):
                problem = "must be finite"
            elif value <= 0:
                problem = "must be > 0"
            else:
                continue
            raise ParameterError(f"estimator {field.name} = {value!r} is invalid: {problem}")


def _floats(*values: float) -> tuple[float, ...]:
    # The state must be floats (FMI Real locals) even if a caller passes ints.
    return tuple(float(v) for v in values)


def _check_step(h: float) -> None:
    if not 0.0 <= h < math.inf:
        raise ParameterError(f"estimator step h = {h!r} s is invalid: must be finite and >= 0")


class RateChannels:
    """The encoder angles and the board's rate channels, unchanged (no state)."""

    state_names: tuple[str, ...] = ()

    def initial_state(self, y: Measurement) -> tuple[float, ...]:
        return ()

    def step(self, y: Measurement, u_prev: tuple[float, float], state: tuple[float, ...],
             h: float) -> tuple[Estimate, tuple[float, ...]]:
        _check_step(h)
        return (y[0], y[1], y[2], y[3]), state


class FilteredDifference:
    """Backward difference of each angle through a first-order low-pass; angles pass through.

    Per axis, with r_k = (q_k - q_{k-1}) / h the mean slope over the last step,

        v_k = a v_{k-1} + (1 - a) r_k,   a = exp(-2 pi cutoff_hz h):

    the filter 1 / (1 + s / (2 pi cutoff_hz)) discretised exactly for r held over the step
    (zero-order hold), so its pole is exp(-2 pi cutoff_hz h). The first difference is taken
    against the initial measurement, so the first step has no spike.
    """

    state_names = ("theta_prev", "psi_prev", "theta_dot", "psi_dot")

    def __init__(self, cutoff_hz: float) -> None:
        self.cutoff_hz = cutoff_hz

    def initial_state(self, y: Measurement) -> tuple[float, ...]:
        return _floats(y[0], y[1], y[2], y[3])

    def step(self, y: Measurement, u_prev: tuple[float, float], state: tuple[float, ...],
             h: float) -> tuple[Estimate, tuple[float, ...]]:
        _check_step(h)
        theta_prev, psi_prev, theta_dot, psi_dot = state
        if h == 0.0:
            return (y[0], y[1], theta_dot, psi_dot), state
        theta, psi = float(y[0]), float(y[1])
        # 1 - a without the cancellation of 1 - exp(x) for small cutoff_hz * h.
        blend = -math.expm1(-2.0 * math.pi * self.cutoff_hz * h)
        theta_dot += blend * ((theta - theta_prev) / h - theta_dot)
        psi_dot += blend * ((psi - psi_prev) / h - psi_dot)
        return (theta, psi, theta_dot, psi_dot), (theta, psi, theta_dot, psi_dot)


LEVANT_LAMBDA_0 = 1.5
LEVANT_LAMBDA_1 = 1.1
"""Levant's (1998) gains: z0' = -1.5 sqrt(L) |z0 - f|^(1/2) sign(z0 - f) + z1,
z1' = -1.1 L sign(z0 - f)."""


def levant_step(z0: float, z1: float, f: float, big_l: float, h: float) -> tuple[float, float]:
    """One implicit Euler step of Levant's differentiator to the sample ``f`` (rad).

    Both right-hand sides are taken at the new error sigma = z0' - f (z0', z1' the new
    values), sign being set-valued at 0 (any value in [-1, 1]):

        z0' = z0 + h (-l0 sqrt(L) |sigma|^(1/2) sign(sigma) + z1'),   z1' = z1 - h l1 L sign(sigma)

    With a = z0 + h z1 - f: if |a| <= l1 L h^2, sigma = 0 (the discrete sliding mode);
    otherwise sign(sigma) = sign(a) and r = |sigma|^(1/2) solves r^2 + l0 sqrt(L) h r =
    |a| - l1 L h^2, a quadratic in closed form. Why implicit (as Acary and Brogliato,
    Systems & Control Letters 59, 2010, and Brogliato, Polyakov and Efimov's implicit
    super-twisting, IEEE TAC 2020): explicit Euler chatters by l1 L h in z1 even on an exact
    signal, and the sqrt term overshoots for |sigma| below about L h^2; the implicit step
    settles exactly, is stable for every h, costs one square root, and still moves z1 by at
    most l1 L h per step (what makes the differentiator robust to noise).

    Returns
    -------
    (z0, z1) : tuple of float
        The new angle (rad) and rate (rad/s) of the differentiator.
    """
    a = z0 + h * z1 - f
    sliding = LEVANT_LAMBDA_1 * big_l * h * h
    if abs(a) <= sliding:
        return f, z1 - a / h
    b = LEVANT_LAMBDA_0 * math.sqrt(big_l) * h
    c = abs(a) - sliding
    r = 2.0 * c / (b + math.sqrt(b * b + 4.0 * c))  # the positive root, without cancellation
    sign = math.copysign(1.0, a)
    return f + sign * r * r, z1 - sign * LEVANT_LAMBDA_1 * big_l * h


class LevantDifferentiator:
    """Levant's first-order robust exact differentiator per axis (A. Levant, "Robust exact
    differentiation via sliding mode technique", Automatica 34(3), 1998), stepped by
    :func:`levant_step`. Outputs the measured angle and z1.

    With |f''| <= L it converges in finite time; with measurement noise of magnitude eps its
    rate error is of order sqrt(L eps), and with sampling alone of order L h.
    """

    state_names = ("z0_theta", "z1_theta", "z0_psi", "z1_psi")

    def __init__(self, big_l_theta: float, big_l_psi: float) -> None:
        self.big_l_theta = big_l_theta
        self.big_l_psi = big_l_psi

    def initial_state(self, y: Measurement) -> tuple[float, ...]:
        return _floats(y[0], y[2], y[1], y[3])

    def step(self, y: Measurement, u_prev: tuple[float, float], state: tuple[float, ...],
             h: float) -> tuple[Estimate, tuple[float, ...]]:
        _check_step(h)
        if h == 0.0:
            return (y[0], y[1], state[1], state[3]), state
        z0_theta, z1_theta = levant_step(state[0], state[1], float(y[0]), self.big_l_theta, h)
        z0_psi, z1_psi = levant_step(state[2], state[3], float(y[1]), self.big_l_psi, h)
        return (y[0], y[1], z1_theta, z1_psi), (z0_theta, z1_theta, z0_psi, z1_psi)


# --- Kalman --------------------------------------------------------------------------------

@dataclass(frozen=True)
class AxisFilter:
    """One axis's discrete model and steady-state Kalman gain at one step h."""

    phi: Matrix2                 # state transition of (q rad, q' rad/s)
    gamma: tuple[float, float]   # response to a unit torque (N*m) held over h
    gain: tuple[float, float]    # K: correction of (q, q') per rad of innovation
    spectral_radius: float       # of the error dynamics (I - K C) phi


class KalmanFilter:
    """A steady-state Kalman filter per axis on the model linearised about theta = 0.

    Per axis, J q'' = -D q' - K q + tau, state (q, q'), measured q. Pitch: J = M_pp(0),
    D = Dp, K = dG/dtheta(0) = K_sp (the pendulum's m_h g l_cm cos theta has no slope at 0
    and enters as the constant torque G(0) = m_h g l_cm - K_sp sin(theta_rest), subtracted
    from the input; the slope K_sp cos(theta_rest) is taken as K_sp). Yaw:
    J = M_yy(0), D = Dy, K = 0. The input is the axis torque of the voltages applied over the
    last step, D_t Lambda sat(V) (the plant limits them to V_max), discretised with zero-order
    hold (:func:`zoh`). Process noise: a voltage of std ``process_std_V`` on each motor, held
    over the step, so Q = sigma_tau^2 gamma gamma' with sigma_tau^2 the sum of that axis's
    (D_t Lambda_ij)^2 sigma_V^2; the axes' correlation is ignored (one filter per axis).

    The gains are computed at the first step with h > 0 and kept for that h (a new h
    recomputes them). Each step predicts with the model and corrects with the new angle; the
    estimate is the corrected (a-posteriori) state, whose error evolves by (I - K C) phi.

    Raises
    ------
    ParameterError
        At the first step with a new h, if (I - K C) phi of an axis has spectral radius
        >= 1: a mode on the unit circle that no noise reaches, such as the free yaw angle of
        a model without yaw torque authority.
    """

    state_names = ("theta", "psi", "theta_dot", "psi_dot")

    def __init__(self, model: PlantParameters, settings: EstimatorSettings) -> None:
        self.model = model
        self.dynamics = d = Aero2Dynamics(model)
        jp, jy = d.inertia(0.0)
        self.axes = ((jp, model.Dp, model.K_sp), (jy, model.Dy, 0.0))
        sigma_v = settings.process_std_V
        self.torque_std = (math.hypot(d.b_pp, d.b_py) * sigma_v,
                           math.hypot(d.b_yp, d.b_yy) * sigma_v)
        self.measurement_std = (settings.measurement_std_theta, settings.measurement_std_psi)
        self._h = math.nan
        self._filters: tuple[AxisFilter, AxisFilter] | None = None

    def filters(self, h: float) -> tuple[AxisFilter, AxisFilter]:
        """The pitch and yaw filters at step ``h`` (s), computed once per h."""
        if h != self._h:
            self._filters = tuple(self._axis_filter(axis, h) for axis in range(2))
            self._h = h
        return self._filters

    def _axis_filter(self, axis: int, h: float) -> AxisFilter:
        phi, gamma = zoh(*self.axes[axis], h)
        variance = self.torque_std[axis] ** 2
        q = (variance * gamma[0] * gamma[0], variance * gamma[0] * gamma[1],
             variance * gamma[1] * gamma[0], variance * gamma[1] * gamma[1])
        p = steady_state_prior(phi, q, self.measurement_std[axis] ** 2)
        innovation_variance = p[0] + self.measurement_std[axis] ** 2
        gain = (p[0] / innovation_variance, p[2] / innovation_variance)
        error = mul((1.0 - gain[0], 0.0, -gain[1], 1.0), phi)  # I - K C with C = [1, 0]
        rho = spectral_radius(error)
        if not is_schur_stable(error):
            name = ("pitch", "yaw")[axis]
            raise ParameterError(
                f"estimator kalman: the observer is unstable on {name} at h = {h!r} s "
                f"(spectral radius of (I - K C) A = {rho:.6g}, not < 1): check process_std_V "
                f"and the model's torque gains and damping")
        return AxisFilter(phi, gamma, gain, rho)

    def initial_state(self, y: Measurement) -> tuple[float, ...]:
        return _floats(y[0], y[1], y[2], y[3])

    def step(self, y: Measurement, u_prev: tuple[float, float], state: tuple[float, ...],
             h: float) -> tuple[Estimate, tuple[float, ...]]:
        _check_step(h)
        if h == 0.0:
            return (state[0], state[1], state[2], state[3]), state
        pitch, yaw = self.filters(h)
        v_max = self.model.V_max
        tau_p, tau_y = self.dynamics.torques(saturate(u_prev[0], v_max), saturate(u_prev[1], v_max))
        tau_p -= self.dynamics.gravity(0.0, 0.0, 1.0)  # G(0): the linear model's offset
        theta, theta_dot = _correct(pitch, state[0], state[2], tau_p, y[0])
        psi, psi_dot = _correct(yaw, state[1], state[3], tau_y, y[1])
        estimate = (theta, psi, theta_dot, psi_dot)
        return estimate, estimate


def _correct(f: AxisFilter, q: float, q_dot: float, tau: float,
             measured: float) -> tuple[float, float]:
    """Predict (q, q') over the step under torque ``tau``, then correct with ``measured``."""
    phi, gamma = f.phi, f.gamma
    q_pred = phi[0] * q + phi[1] * q_dot + gamma[0] * tau
    q_dot_pred = phi[2] * q + phi[3] * q_dot + gamma[1] * tau
    innovation = measured - q_pred
    return q_pred + f.gain[0] * innovation, q_dot_pred + f.gain[1] * innovation


Estimator = RateChannels | FilteredDifference | LevantDifferentiator | KalmanFilter


def make_estimator(method: str, model: PlantParameters, settings: EstimatorSettings) -> Estimator:
    """The estimator of ``method`` (one of :data:`METHODS`); ``model`` is used by ``kalman``.

    Raises
    ------
    ParameterError
        For an unknown method.
    """
    if method == "rate_channels":
        return RateChannels()
    if method == "filtered_difference":
        return FilteredDifference(settings.cutoff_hz)
    if method == "levant":
        return LevantDifferentiator(settings.levant_L_theta, settings.levant_L_psi)
    if method == "kalman":
        return KalmanFilter(model, settings)
    raise ParameterError(
        f"estimator method = {method!r} is invalid: must be one of {', '.join(METHODS)}")
