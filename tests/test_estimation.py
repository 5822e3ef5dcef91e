"""The velocity estimators (fmu_src.estimation): each against what theory says it must do,
on signals and on the model's own linear plant, and the interface the estimator FMU uses."""
from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
import scipy.linalg

from fmu_src.estimation import (
    METHODS,
    EstimatorSettings,
    FilteredDifference,
    KalmanFilter,
    LevantDifferentiator,
    make_estimator,
)
from fmu_src.exceptions import ParameterError
from fmu_src.linear2 import is_schur_stable, spectral_radius, steady_state_prior, zoh

H = 0.002                        # s, the Aero 2's 500 Hz
Q_PITCH = 2 * math.pi / 2880     # rad, one pitch encoder count
Q_YAW = 2 * math.pi / 4096


def quantize(angles, q: float):
    """Angles (rad, array) rounded to the nearest encoder count of q rad."""
    return q * np.round(np.asarray(angles) / q)


def run(estimator, measurements, voltages, h=H):
    """Estimates (array, one row per measurement after the first) of a measurement sequence;
    ``voltages[k]`` were applied between measurement k and k + 1."""
    state = estimator.initial_state(tuple(measurements[0]))
    out = []
    for k in range(1, len(measurements)):
        estimate, state = estimator.step(tuple(measurements[k]), voltages[k - 1], state, h)
        out.append(estimate)
    return np.array(out)


# --- rate_channels -------------------------------------------------------------------------

def test_rate_channels_pass_the_measurement_through_exactly(aero2):
    estimator = make_estimator("rate_channels", aero2, EstimatorSettings())
    y = (0.123456789, -2.5, 0.75, -1e-9)
    state = estimator.initial_state(y)
    estimate, new_state = estimator.step(y, (3.0, -4.0), state, H)
    assert estimate == y and new_state == state


# --- filtered_difference -------------------------------------------------------------------

def test_filtered_difference_has_the_transfer_function_of_its_discretisation():
    """theta = sin(w t) at 5 Hz, sampled at 2 ms, cut-off 20 Hz. After the transient (the
    pole a = exp(-2 pi 20 h) = 0.78 leaves a^500 ~ 1e-55 of it after 1 s) the rate is
    |H| sin(w t + arg H) with H(z) = (1 - 1/z)/h * (1 - a)/(1 - a/z) at z = exp(j w h):
    fitted over whole periods it must match to 1e-6. Against w cos(w t) the continuous
    filter would give gain 1/sqrt(1 + (f/fc)^2) = 0.97014 and phase -atan(f/fc) = -14.04 deg;
    the discretisation must stay within 0.1 % and 0.5 deg of that (measured 5e-7 and 0.075
    deg; one sample of delay would be w h = 3.6 deg)."""
    f, fc = 5.0, 20.0
    w = 2 * math.pi * f
    estimator = FilteredDifference(fc)
    t = np.arange(0, int(3.0 / H) + 1) * H
    measurements = np.column_stack([np.sin(w * t)] + [np.zeros_like(t)] * 3)
    rate = run(estimator, measurements, [(0.0, 0.0)] * len(t))[:, 2]
    t = t[1:]
    tail = t >= 1.0 - 1e-12                  # 2 s: 10 whole periods
    basis = np.column_stack([np.sin(w * t[tail]), np.cos(w * t[tail])])
    (alpha, beta), *_ = np.linalg.lstsq(basis, rate[tail], rcond=None)
    fitted = complex(alpha, beta)            # rate = Im(fitted exp(j w t))
    a = math.exp(-2 * math.pi * fc * H)
    z = cmath.exp(1j * w * H)
    expected = (1 - 1 / z) / H * (1 - a) / (1 - a / z)
    assert abs(fitted - expected) <= 1e-6 * abs(expected)

    gain = abs(fitted) / w                   # against w cos(w t) = Im(j w exp(j w t))
    phase = math.degrees(cmath.phase(fitted / 1j))
    assert gain == pytest.approx(1 / math.sqrt(1 + (f / fc) ** 2), rel=1e-3)
    assert phase == pytest.approx(-math.degrees(math.atan(f / fc)), abs=0.5)


# --- levant --------------------------------------------------------------------------------

A_SIG, W_SIG, B_SIG = 0.2, 2.0, 0.3
"""f(t) = 0.2 sin(2 t) + 0.3 t: |f''| <= 0.2 * 2^2 = 0.8 rad/s^2 < L = 1 (the default)."""


def levant_rate_error(q: float, rate_error_0: float, seconds: float = 20.0):
    """(t, |z1 - f'|) of the default pitch differentiator on f, quantized to q (0: exact)."""
    t = np.arange(0, int(seconds / H) + 1) * H
    f = A_SIG * np.sin(W_SIG * t) + B_SIG * t
    f_dot = A_SIG * W_SIG * np.cos(W_SIG * t) + B_SIG
    if q:
        f = quantize(f, q)
    measurements = np.column_stack([f, np.zeros_like(t), f_dot + rate_error_0, np.zeros_like(t)])
    settings = EstimatorSettings()
    rate = run(LevantDifferentiator(settings.levant_L_theta, settings.levant_L_psi), measurements,
               [(0.0, 0.0)] * len(t))[:, 2]
    return t[1:], np.abs(rate - f_dot[1:])


def test_levant_converges_in_finite_time_from_a_wrong_rate():
    """Started 1 rad/s off, the rate error falls below L h = 0.002 rad/s within 2.5 s and
    stays there to 20 s (measured: 2.0 s, then at most h max|f''| / 2 = 0.0008 rad/s: the
    implicit step's discrete sliding mode, where z1 is the backward difference). Started 3
    rad/s off it takes longer (measured 4.4 s): z1 can only move by 1.1 L per second."""
    t, error = levant_rate_error(0.0, 1.0)
    assert error[0] > 0.9
    assert np.all(error[t >= 2.5] < 1.0 * H)
    assert error[t >= 5.0].max() <= H * A_SIG * W_SIG**2 / 2 * (1 + 1e-6)
    t, error = levant_rate_error(0.0, 3.0)
    assert np.all(error[t >= 5.0] < 1.0 * H)


def test_levant_error_with_encoder_quantization_is_of_order_sqrt_L_q():
    """The same signal through a 2880-count encoder: after convergence the rate error stays
    below 2 sqrt(L q) = 0.093 rad/s (Levant's accuracy order for noise of size q; measured
    at most 1.18 sqrt(L q) = 0.055, RMS 0.026 rad/s)."""
    t, error = levant_rate_error(Q_PITCH, 1.0)
    bound = 2 * math.sqrt(EstimatorSettings().levant_L_theta * Q_PITCH)
    assert error[t >= 5.0].max() < bound


# --- kalman --------------------------------------------------------------------------------

def test_zoh_is_the_matrix_exponential_of_the_axis_model():
    """Against scipy's expm of [[A, B], [0, 0]] h, for pitch (stiffness, complex poles), yaw
    (a free integrator), a double integrator and a step long enough to need squaring."""
    for inertia, damping, stiffness, h in ((0.0232, 0.00199, 0.00744, H), (0.0238, 0.00192, 0.0, H),
                                           (1.0, 0.0, 0.0, 0.01), (0.0232, 0.00199, 0.00744, 5.0)):
        phi, gamma = zoh(inertia, damping, stiffness, h)
        augmented = np.array([[0, 1, 0], [-stiffness / inertia, -damping / inertia, 1 / inertia],
                              [0, 0, 0]]) * h
        exact = scipy.linalg.expm(augmented)
        np.testing.assert_allclose(np.reshape(phi, (2, 2)), exact[:2, :2], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(gamma, exact[:2, 2], rtol=1e-13)


def test_riccati_solution_is_scipys(aero2):
    """The doubling iteration's P solves the filter's DARE as scipy's solver does."""
    kalman = KalmanFilter(aero2, EstimatorSettings())
    for axis in range(2):
        phi, gamma = zoh(*kalman.axes[axis], H)
        q = kalman.torque_std[axis] ** 2 * np.outer(gamma, gamma)
        r = kalman.measurement_std[axis] ** 2
        p = steady_state_prior(phi, tuple(q.ravel()), r)
        expected = scipy.linalg.solve_discrete_are(np.reshape(phi, (2, 2)).T, [[1.0], [0.0]],
                                                   q, [[r]])
        np.testing.assert_allclose(np.reshape(p, (2, 2)), expected, rtol=1e-10)


def error_dynamics(f) -> np.ndarray:
    """(I - K C) phi of an axis filter, C = [1, 0]."""
    return (np.eye(2) - np.outer(f.gain, [1.0, 0.0])) @ np.reshape(f.phi, (2, 2))


def linear_plant(kalman: KalmanFilter, seconds: float, voltage_noise=None):
    """The estimator's own linear model simulated exactly (its ZOH matrices) under a known
    voltage sequence; ``voltage_noise`` (n x 2, V) is added to what the plant gets and not
    told to the estimator. Returns (states n+1 x 4 as (theta, psi, theta', psi'), voltages)."""
    pitch, yaw = kalman.filters(H)
    n = int(round(seconds / H))
    t = np.arange(n) * H
    voltages = np.column_stack([2.0 + 3.0 * np.sin(2 * math.pi * 0.3 * t),
                                4.0 * np.sin(2 * math.pi * 0.2 * t + 1.0)])
    applied = voltages if voltage_noise is None else voltages + voltage_noise
    x = np.zeros((n + 1, 4))
    for k in range(n):
        tau_p, tau_y = kalman.dynamics.torques(*applied[k])
        for f, (q, q_dot), tau in ((pitch, (0, 2), tau_p), (yaw, (1, 3), tau_y)):
            x[k + 1, q] = f.phi[0] * x[k, q] + f.phi[1] * x[k, q_dot] + f.gamma[0] * tau
            x[k + 1, q_dot] = f.phi[2] * x[k, q] + f.phi[3] * x[k, q_dot] + f.gamma[1] * tau
    return x, [tuple(v) for v in voltages]


def test_kalman_error_decays_on_the_exact_linear_plant(aero2):
    """Started 0.01 rad and 0.5 rad/s off on each axis, on an exact measurement: the error is
    exactly ((I - K C) phi)^k e0 (to rounding), the spectral radius is below 1 (numpy's
    eigenvalues agree), and the error falls by more than 100 within 2 s (measured: by 100
    after 1.45 s on pitch, 0.87 s on yaw; the default noises give error poles of 4.47 and
    7.39 rad/s at damping 0.71, so pitch needs 1.46 s for a factor of 100)."""
    kalman = KalmanFilter(aero2, EstimatorSettings())
    x, voltages = linear_plant(kalman, 2.0)
    offset = np.array([0.01, -0.01, 0.5, -0.5])
    measurements = np.column_stack([x[:, 0], x[:, 1], x[:, 2] + offset[2], x[:, 3] + offset[3]])
    state = kalman.initial_state(tuple(measurements[0]))
    state = (state[0] + offset[0], state[1] + offset[1], state[2], state[3])
    errors = [np.array(state) - x[0]]
    for k in range(1, len(x)):
        estimate, state = kalman.step(tuple(measurements[k]), voltages[k - 1], state, H)
        errors.append(np.array(estimate) - x[k])
    errors = np.array(errors)
    for f, (q, q_dot) in zip(kalman.filters(H), ((0, 2), (1, 3))):
        m = error_dynamics(f)
        assert f.spectral_radius < 1
        assert f.spectral_radius == pytest.approx(max(abs(np.linalg.eigvals(m))), rel=1e-12)
        predicted = np.linalg.matrix_power(m, len(x) - 1) @ errors[0, [q, q_dot]]
        np.testing.assert_allclose(errors[-1, [q, q_dot]], predicted, rtol=1e-6, atol=1e-12)
        size = np.abs(errors[:, [q, q_dot]]).max(axis=1)
        assert size[-1] < size[0] / 100


def test_kalman_takes_the_models_gravity_torque_as_known(paper):
    """The paper's set (m_h g l_cm = 7.72 N*m): at rest at theta = 0 under the voltages whose
    torque is exactly G(0), the estimate stays at rest; without G(0) in the model the
    first step alone would predict theta'' = 7.72 / 0.155 = 50 rad/s^2."""
    kalman = make_estimator("kalman", paper, EstimatorSettings())
    g0 = paper.m_h * paper.g * paper.l_cm
    thrust = paper.D_t * np.array([[paper.Kpp, paper.Kpy], [paper.Kyp, paper.Kyy]])
    holding = tuple(float(v) for v in np.linalg.solve(thrust, [g0, 0.0]))
    state = kalman.initial_state((0.0, 0.0, 0.0, 0.0))
    for _ in range(100):
        estimate, state = kalman.step((0.0, 0.0, 0.0, 0.0), holding, state, H)
    assert estimate == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)


def test_kalman_refuses_an_observer_that_does_not_converge(aero2):
    """No yaw torque authority: no noise reaches psi, the gain is 0 and the free integrator
    psi is never corrected (spectral radius exactly 1)."""
    no_yaw = aero2.with_values(Kyp=0.0, Kyy=0.0)
    kalman = make_estimator("kalman", no_yaw, EstimatorSettings())
    state = kalman.initial_state((0.0, 0.0, 0.0, 0.0))
    kalman.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0), state, 0.0)   # h = 0 needs no gain
    with pytest.raises(ParameterError, match=r"estimator kalman: the observer is unstable on yaw"):
        kalman.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0), state, H)


def test_kalman_rate_error_with_quantized_angles_is_far_below_the_filtered_difference(aero2):
    """30 s of the linear plant with the voltage noise the filter assumes (0.5 V per step,
    seeded), measured through the Aero 2's encoders (2880 and 4096 counts). Rate RMS error
    after 5 s: the Kalman filter at most a fifth of filtered_difference at the Kalman's own
    error bandwidth (4.47 rad/s = 0.71 Hz on pitch, 7.39 rad/s = 1.18 Hz on yaw) and at the
    default 20 Hz. Measured (pitch, yaw), rad/s: Kalman 0.00050, 0.00045; difference at the
    Kalman's bandwidth 0.0134, 0.0183; at 20 Hz 0.056, 0.054. The comparison favours the
    filter: it knows the input and the model exactly."""
    settings = EstimatorSettings()
    kalman = KalmanFilter(aero2, settings)
    noise = np.random.default_rng(1).standard_normal((int(30.0 / H), 2)) * settings.process_std_V
    x, voltages = linear_plant(kalman, 30.0, noise)
    measurements = np.column_stack([quantize(x[:, 0], Q_PITCH), quantize(x[:, 1], Q_YAW),
                                    x[:, 2], x[:, 3]])
    tail = np.arange(1, len(x)) * H >= 5.0

    def rate_rms(estimator):
        rates = run(estimator, measurements, voltages)[:, 2:]
        return np.sqrt(np.mean((rates[tail] - x[1:][tail, 2:]) ** 2, axis=0))

    kalman_rms = rate_rms(kalman)
    # |ln z| / h of an error pole z: its natural frequency, rad/s.
    poles = [complex(np.linalg.eigvals(error_dynamics(f))[0]) for f in kalman.filters(H)]
    bandwidths = [abs(cmath.log(z)) / H / (2 * math.pi) for z in poles]   # Hz
    for axis, cutoff in enumerate(bandwidths):
        assert kalman_rms[axis] < rate_rms(FilteredDifference(cutoff))[axis] / 5
    assert np.all(kalman_rms < rate_rms(FilteredDifference(settings.cutoff_hz)) / 5)


# --- every method --------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_state_is_floats_h0_gives_the_initial_estimate_first_step_has_no_spike(aero2, method):
    """At rest at pitch 0.1 rad, yaw 0.3 rad, under the voltages that hold the model there
    (pitch torque K_sp 0.1, no yaw torque): h = 0 gives the initial estimate with the state
    unchanged, and a real step with the same measurement keeps the rates at 0 (a difference
    against anything but the initial measurement, or a differentiator started elsewhere,
    would not)."""
    estimator = make_estimator(method, aero2, EstimatorSettings())
    y = (0.1, 0.3, 0, 0)                     # ints too: the state must still be floats
    thrust = aero2.D_t * np.array([[aero2.Kpp, aero2.Kpy], [aero2.Kyp, aero2.Kyy]])
    holding = tuple(float(v) for v in np.linalg.solve(thrust, [aero2.K_sp * y[0], 0.0]))
    state = estimator.initial_state(y)
    assert isinstance(state, tuple) and all(type(v) is float for v in state)
    assert len(state) == len(estimator.state_names)
    estimate, same = estimator.step(y, holding, state, 0.0)
    assert estimate == y and same == state
    estimate, state = estimator.step(y, holding, state, H)
    assert estimate[:2] == pytest.approx(y[:2], abs=1e-15)
    assert estimate[2:] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert all(type(v) is float for v in state)


@pytest.mark.parametrize("method", METHODS)
def test_a_restored_state_repeats_the_same_steps_and_h0_holds_the_estimate(aero2, method):
    """What FMU get/set state relies on: the state tuple is all there is to restore. And
    h = 0 later in a run (an event iteration) returns the last estimate, state unchanged."""
    estimator = make_estimator(method, aero2, EstimatorSettings())
    t = np.arange(0, 400) * H
    ys = [tuple(row) for row in np.column_stack([quantize(0.1 * np.sin(3 * t), Q_PITCH),
                                                 quantize(0.5 * t, Q_YAW), 0.3 * np.cos(3 * t),
                                                 np.full_like(t, 0.5)])]

    def steps(state, start, stop):
        trace = []
        for k in range(start, stop):
            estimate, state = estimator.step(ys[k], (1.0, -1.0), state, H)
            trace.append((estimate, state))
        return trace

    last_estimate, saved = steps(estimator.initial_state(ys[0]), 1, 200)[-1]
    assert estimator.step(ys[199], (1.0, -1.0), saved, 0.0) == (last_estimate, saved)
    assert steps(saved, 200, 400) == steps(saved, 200, 400)


def test_spectral_radius_and_schur_stability_of_2x2_matrices():
    """Real, complex and marginal eigenvalues against numpy, and the marginal case decided
    exactly: a free integrator with no gain is not stable, one a hair inside is."""
    for m in ((0.5, 0.2, 0.1, -0.9), (0.9, 0.3, -0.3, 0.9), (-1.2, 0.0, 0.0, 0.1),
              (1.0, H, 0.0, 0.99)):
        expected = max(abs(np.linalg.eigvals(np.reshape(m, (2, 2)))))
        assert spectral_radius(m) == pytest.approx(expected, rel=1e-14)
    assert is_schur_stable((0.5, 0.2, 0.1, -0.9)) and is_schur_stable((0.9, 0.3, -0.3, 0.9))
    assert not is_schur_stable((-1.2, 0.0, 0.0, 0.1))
    assert not is_schur_stable((1.0, H, 0.0, math.exp(-0.0807 * H)))
    assert is_schur_stable((1.0 - 1e-12, H, 0.0, math.exp(-0.0807 * H)))
    assert not is_schur_stable((0.9, 0.5, -2.0, 0.9))       # complex pair outside


@pytest.mark.parametrize("field, value, problem", [
    ("cutoff_hz", -1.0, "must be > 0"),
    ("cutoff_hz", 0.0, "must be > 0"),
    ("cutoff_hz", math.nan, "must be finite"),
    ("levant_L_theta", 0.0, "must be > 0"),
    ("levant_L_psi", math.inf, "must be finite"),
    ("process_std_V", -0.5, "must be > 0"),
    ("measurement_std_theta", 0.0, "must be > 0"),
    ("measurement_std_psi", "1e-3", "must be a number"),
])
def test_bad_settings_are_refused_naming_the_field(field, value, problem):
    with pytest.raises(ParameterError) as caught:
        EstimatorSettings(**{field: value})
    message = str(caught.value)
    assert message == f"estimator {field} = {value!r} is invalid: {problem}"
    assert "\n" not in message


def test_unknown_method_and_bad_step_are_refused(aero2):
    with pytest.raises(ParameterError, match="estimator method = 'euler' is invalid: must be "
                       "one of rate_channels, filtered_difference, levant, kalman"):
        make_estimator("euler", aero2, EstimatorSettings())
    for method in METHODS:
        estimator = make_estimator(method, aero2, EstimatorSettings())
        state = estimator.initial_state((0.0, 0.0, 0.0, 0.0))
        for h in (-H, math.nan, math.inf):
            with pytest.raises(ParameterError, match="estimator step h = "):
                estimator.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0), state, h)
