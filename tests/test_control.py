"""The IPBSMC law (eqs. 10-25): with a perfect model it makes V = 1/2 s^T M s decrease at
exactly V' = -sum gamma_i s_i sigma(s_i) (eq. 20, with eq. 14 as corrected in the notes);
the sampled controller's integral, its start on the surface or at 0."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fmu_src.control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.dynamics import Aero2Dynamics
from fmu_src.exceptions import ParameterError
from fmu_src.plant import Aero2Plant, initial_state
from fmu_src.reference import Sinusoid
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop

GAINS = IPBSMCGains(lambda_theta=3.0, lambda_psi=4.0, lambda_i_theta=2.0, lambda_i_psi=5.0,
                    gamma_theta=0.3, gamma_psi=0.2, phi=0.7)


def _random_instants(seed, count=20):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield dict(
            theta=rng.uniform(-1.2, 1.2), psi=rng.uniform(-3, 3),
            theta_dot=rng.uniform(-2, 2), psi_dot=rng.uniform(-2, 2),
            ref_theta=tuple(rng.uniform(-1, 1, 3)), ref_psi=tuple(rng.uniform(-1, 1, 3)),
            e_int=tuple(rng.uniform(-0.3, 0.3, 2)),
        )


def _lyapunov_rate(params, gains, x, via):
    """(V', -sum gamma_i s_i sigma(s_i)) at instant ``x`` with the plant's own dynamics.

    s' comes from the plant's continuous equations under the law's torques; V' = s^T M s' +
    1/2 s^T M' s with M = diag(Jp + c, Jy + c cos^2 theta - Jy_pitch sin^2 theta), M' its
    time derivative, c = m_h l_cm^2 (written out here, not taken from the code)."""
    law = IPBSMCLaw(params, gains)
    dyn = Aero2Dynamics(params)
    k = gains
    theta, psi, theta_dot, psi_dot = x["theta"], x["psi"], x["theta_dot"], x["psi_dot"]
    (r_t, rd_t, rdd_t), (r_p, rd_p, rdd_p) = x["ref_theta"], x["ref_psi"]
    e_t, e_p = theta - r_t, psi - r_p
    ed_t, ed_p = theta_dot - rd_t, psi_dot - rd_p
    s_t = ed_t + k.lambda_theta * e_t + k.lambda_i_theta * x["e_int"][0]
    s_p = ed_p + k.lambda_psi * e_p + k.lambda_i_psi * x["e_int"][1]
    if via == "torques":
        tau = law.torques(theta, theta_dot, psi_dot, e_t, e_p, ed_t, ed_p, rdd_t, rdd_p, s_t, s_p)
    else:  # the voltages of eq. 25, turned back into torques by the plant's tau = D_t Lambda u
        out = law.evaluate((theta, psi, theta_dot, psi_dot), x["ref_theta"], x["ref_psi"],
                           *x["e_int"])
        assert (out.s_theta, out.s_psi) == (pytest.approx(s_t, abs=1e-14), pytest.approx(s_p, abs=1e-14))
        assert (out.Vp, out.Vy) == (out.Vp_demand, out.Vy_demand)  # V_max = inf
        tau = dyn.torques(out.Vp, out.Vy)
    thdd, psdd = dyn.accelerations(theta, theta_dot, psi_dot, *tau)
    sd_t = (thdd - rdd_t) + k.lambda_theta * ed_t + k.lambda_i_theta * e_t
    sd_p = (psdd - rdd_p) + k.lambda_psi * ed_p + k.lambda_i_psi * e_p
    c = params.m_h * params.l_cm**2
    m11 = params.Jp + c
    m22 = params.Jy + c * math.cos(theta) ** 2 - params.Jy_pitch * math.sin(theta) ** 2
    m22_dot = -2.0 * (c + params.Jy_pitch) * math.sin(theta) * math.cos(theta) * theta_dot
    v_dot = s_t * m11 * sd_t + s_p * m22 * sd_p + 0.5 * s_p * m22_dot * s_p
    if gains.use_sign:
        sig = (np.sign(s_t), np.sign(s_p))
    else:
        sig = (math.tanh(s_t / gains.phi), math.tanh(s_p / gains.phi))
    expected = -(gains.gamma_theta * s_t * sig[0] + gains.gamma_psi * s_p * sig[1])
    return v_dot, expected, m22_dot * s_p * s_p


@pytest.mark.parametrize("via", ["torques", "evaluate"])
def test_lyapunov_derivative_perfect_model(paper, via):
    """Paper set (m_h l_cm^2 = 0.13 kg m^2, so M' matters), no voltage limit: at 20 random
    states V' = -sum gamma_i s_i tanh(s_i/phi) to 1e-9 relative, through the torques of eq. 17
    and through the voltages of eq. 25."""
    assert math.isinf(paper.V_max)
    mprime_seen = 0.0
    for x in _random_instants(1):
        v_dot, expected, mprime_term = _lyapunov_rate(paper, GAINS, x, via)
        assert expected < 0
        assert v_dot == pytest.approx(expected, rel=1e-9)
        mprime_seen = max(mprime_seen, abs(mprime_term) / abs(expected))
    # The 1/2 s^T M' s term is not negligible in these states: dropping it (-1/2 M' s in eq.
    # 17 without its counterpart in eq. 14) would break the identity by far more than 1e-9.
    assert mprime_seen > 1e-2


def test_lyapunov_derivative_aero2(aero2):
    """Same identity for the aero2 set (stiffness K_sp, D_t = 0.167 m) with the voltage
    limit lifted: its M' comes from the beam and rotors that turn with pitch (Jy_pitch), with
    no gravity term, and the passivity term is what keeps the identity; without it V' is
    off by exactly 1/2 s^T M' s."""
    params = aero2.with_values(V_max=math.inf)
    mprime_seen = 0.0
    for x in _random_instants(2):
        v_dot, expected, mprime_term = _lyapunov_rate(params, GAINS, x, "evaluate")
        mprime_seen = max(mprime_seen, abs(mprime_term))
        assert v_dot == pytest.approx(expected, rel=1e-9)
        v_dot_without, _, _ = _lyapunov_rate(params, replace(GAINS, passivity_term=False), x,
                                             "evaluate")
        assert v_dot_without - v_dot == pytest.approx(0.5 * mprime_term, rel=1e-6, abs=1e-15)
    assert mprime_seen > 1e-3


def test_lyapunov_derivative_sign(paper):
    """With use_sign (eq. 18) the identity is V' = -sum gamma_i |s_i|."""
    gains = IPBSMCGains(**{**GAINS.__dict__, "use_sign": True})
    for x in _random_instants(3):
        v_dot, expected, _ = _lyapunov_rate(paper, gains, x, "torques")
        assert v_dot == pytest.approx(expected, rel=1e-9)


def test_use_sign_switches_by_sign(paper):
    """use_sign makes the robustness term -gamma*sign(s): a full -gamma for tiny s > 0, +gamma
    for s < 0 and 0 at s = 0, where tanh(s/phi) would give almost nothing."""
    args = (0.1, 0.2, -0.3, 0.01, 0.02, 0.03, 0.04, 0.5, -0.5)
    base = IPBSMCGains(gamma_theta=0.0, gamma_psi=0.0)
    signed = IPBSMCGains(gamma_theta=0.3, gamma_psi=0.2, use_sign=True)
    smooth = IPBSMCGains(gamma_theta=0.3, gamma_psi=0.2, phi=0.05)
    for s_t, s_p, sign_t, sign_p in ((1e-9, -1e-9, 1, -1), (0.0, 0.0, 0, 0), (5.0, -5.0, 1, -1)):
        tau0 = IPBSMCLaw(paper, base).torques(*args, s_t, s_p)
        tau_sign = IPBSMCLaw(paper, signed).torques(*args, s_t, s_p)
        assert tau_sign[0] - tau0[0] == pytest.approx(-0.3 * sign_t, abs=1e-12)
        assert tau_sign[1] - tau0[1] == pytest.approx(-0.2 * sign_p, abs=1e-12)
    tau0 = IPBSMCLaw(paper, base).torques(*args, 1e-9, -1e-9)
    tau_tanh = IPBSMCLaw(paper, smooth).torques(*args, 1e-9, -1e-9)
    assert abs(tau_tanh[0] - tau0[0]) < 1e-7  # tanh(2e-8) * 0.3


def test_sign_accepts_numpy_scalars(paper):
    """use_sign works for numpy float inputs too (a numpy bool difference raised TypeError)."""
    law = IPBSMCLaw(paper, IPBSMCGains(use_sign=True))
    args = [np.float64(v) for v in (0.1, 0.2, -0.3, 0.01, 0.02, 0.03, 0.04, 0.5, -0.5, 0.7, -0.7)]
    expected = law.torques(*[float(v) for v in args])
    assert law.torques(*args) == pytest.approx(expected, rel=1e-15)


def test_singular_lambda_raises(paper):
    """Eq. 25 needs Lambda^-1: Kpp*Kyy == Kpy*Kyp is refused with a ParameterError that says so."""
    singular = paper.with_values(Kpp=0.002, Kyy=0.003, Kpy=0.001, Kyp=0.006)
    assert singular.thrust_determinant == pytest.approx(0.0, abs=1e-18)
    with pytest.raises(ParameterError, match="singular"):
        IPBSMCLaw(singular, IPBSMCGains())


def test_invalid_gains_raise():
    """Negative or non-finite gains and phi <= 0 are refused, naming the gain."""
    with pytest.raises(ParameterError, match="gamma_psi"):
        IPBSMCGains(gamma_psi=-1.0)
    with pytest.raises(ParameterError, match="lambda_theta"):
        IPBSMCGains(lambda_theta=math.nan)
    with pytest.raises(ParameterError, match="phi"):
        IPBSMCGains(phi=0.0)


def test_the_ablation_drops_exactly_the_passivity_term(aero2):
    """aero2 (no limit) at theta = 0.4 rad, theta' = 1 rad/s, psi' = 0.5 rad/s on a zero
    reference, no integral: s_psi = 0.5, M'_yy = -2 Jy_pitch sin cos theta' = -0.0219
    sin(0.8) = -0.0157100984 kg*m^2/s, so -1/2 M' s adds 0.0039275246 N*m of yaw torque.
    Through (D_t Lambda)^-1 (det Lambda = 2.39513e-5, D_t = 0.16743) that is
    0.00321 / (D_t det) * 0.0039275246 = 3.1438483 V on Vy and -0.00137 / (D_t det) *
    0.0039275246 = -1.3417670 V on Vp: the law with the term minus the law without."""
    params = aero2.with_values(V_max=math.inf)
    state, zero = (0.4, 0.0, 1.0, 0.5), (0.0, 0.0, 0.0)
    with_term = IPBSMCLaw(params, IPBSMCGains()).evaluate(state, zero, zero, 0.0, 0.0)
    without = IPBSMCLaw(params, IPBSMCGains(passivity_term=False)).evaluate(state, zero, zero,
                                                                           0.0, 0.0)
    assert with_term.s_psi == without.s_psi == 0.5
    assert with_term.Vy - without.Vy == pytest.approx(3.1438483, rel=1e-7)
    assert with_term.Vp - without.Vp == pytest.approx(-1.3417670, rel=1e-7)
    level = (0.0, 0.0, 1.0, 0.5)  # at theta = 0, M' = 0: the switch changes nothing
    assert (IPBSMCLaw(params, IPBSMCGains()).evaluate(level, zero, zero, 0.0, 0.0)
            == IPBSMCLaw(params, IPBSMCGains(passivity_term=False)).evaluate(level, zero, zero, 0.0, 0.0))


def test_voltage_limit_and_demand(aero2):
    """The law's output is limited to +-V_max of its model; the demand is kept unlimited."""
    law = IPBSMCLaw(aero2, IPBSMCGains())
    out = law.evaluate((1.0, -2.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    assert abs(out.Vp_demand) > 24.0 or abs(out.Vy_demand) > 24.0
    assert out.Vp == max(-24.0, min(24.0, out.Vp_demand))
    assert out.Vy == max(-24.0, min(24.0, out.Vy_demand))


def test_sampled_controller_integrates_forward_euler(aero2):
    """The sampled controller evaluates with the integral so far, then adds h*e."""
    ctrl = IPBSMCController(IPBSMCLaw(aero2, IPBSMCGains()))
    out, e_int = ctrl.step((0.2, 0.5, 0.0, 0.0), (0.1, 0.0, 0.0), (0.3, 0.0, 0.0), (0.01, -0.02), 0.002)
    assert not out.saturated  # saturated, the integral would be held (tests/test_baselines.py)
    assert out.e_theta == pytest.approx(0.1) and out.e_psi == pytest.approx(0.2)
    assert e_int == (pytest.approx(0.01 + 0.002 * 0.1), pytest.approx(-0.02 + 0.002 * 0.2))
    k = IPBSMCGains()
    assert out.s_theta == pytest.approx(k.lambda_theta * 0.1 + k.lambda_i_theta * 0.01)


def test_integral_init_surface_starts_on_the_surface(aero2):
    """integral_init = "surface" (the default): at random first samples the integrals are
    -(e' + lambda e) / lambda_i, so that the law's s(0) is 0 on both axes; on an axis with
    lambda_i = 0 the integral stays 0 and s(0) = e' + lambda e there."""
    for x in _random_instants(4, count=10):
        measured = (x["theta"], x["psi"], x["theta_dot"], x["psi_dot"])
        ctrl = IPBSMCController(IPBSMCLaw(aero2, GAINS))
        assert ctrl.integral_init == "surface"
        e_int = ctrl.initial_state(measured, x["ref_theta"], x["ref_psi"])
        out, _ = ctrl.step(measured, x["ref_theta"], x["ref_psi"], e_int, 0.002)
        assert (out.s_theta, out.s_psi) == (pytest.approx(0.0, abs=1e-14), pytest.approx(0.0, abs=1e-14))
        e_theta_dot = x["theta_dot"] - x["ref_theta"][1]
        assert e_int[0] == pytest.approx(-(e_theta_dot + GAINS.lambda_theta * out.e_theta)
                                         / GAINS.lambda_i_theta, rel=1e-12)
        no_psi_integral = IPBSMCGains(**{**GAINS.__dict__, "lambda_i_psi": 0.0})
        ctrl = IPBSMCController(IPBSMCLaw(aero2, no_psi_integral))
        e_int = ctrl.initial_state(measured, x["ref_theta"], x["ref_psi"])
        out, _ = ctrl.step(measured, x["ref_theta"], x["ref_psi"], e_int, 0.002)
        assert e_int[1] == 0.0 and out.s_theta == pytest.approx(0.0, abs=1e-14)
        assert out.s_psi == (x["psi_dot"] - x["ref_psi"][1]) + GAINS.lambda_psi * out.e_psi


def test_integral_init_zero_and_unknown(aero2):
    """integral_init = "zero": the integrals start at 0, s(0) = e' + lambda e. Any other
    value is refused with a ParameterError naming the parameter and the value."""
    ctrl = IPBSMCController(IPBSMCLaw(aero2, GAINS), integral_init="zero")
    measured, ref_theta, ref_psi = (0.1, -0.2, 0.3, 0.4), (0.0, 0.5, 0.0), (0.0, -0.1, 0.0)
    e_int = ctrl.initial_state(measured, ref_theta, ref_psi)
    assert e_int == (0.0, 0.0)
    out, _ = ctrl.step(measured, ref_theta, ref_psi, e_int, 0.002)
    assert out.s_theta == pytest.approx((0.3 - 0.5) + GAINS.lambda_theta * 0.1, rel=1e-15)
    with pytest.raises(ParameterError, match="integral_init = 'surfaces' is invalid"):
        IPBSMCController(IPBSMCLaw(aero2, GAINS), integral_init="surfaces")


def _sliding_variables(params, integral_init, seconds=2.0, h=0.002):
    """max(|s_theta|, |s_psi|) at each sample of a closed loop started off the reference."""
    ctrl = IPBSMCController(IPBSMCLaw(params, IPBSMCGains()), integral_init)
    plant = Aero2Plant(params)
    ref_theta, ref_psi = Sinusoid(0.3, 0.05), Sinusoid(1.0, 0.05)
    x = initial_state(0.1, -0.2, 0.0, 0.0)
    e_int = ctrl.initial_state(x[:4], ref_theta.evaluate(0.0), ref_psi.evaluate(0.0))
    s = []
    for k in range(int(round(seconds / h))):
        out, e_int = ctrl.step(x[:4], ref_theta.evaluate(k * h), ref_psi.evaluate(k * h), e_int, h)
        assert not out.saturated
        x = plant.step(x, out.Vp, out.Vy, 0.0, 0.0, h)
        s.append(max(abs(out.s_theta), abs(out.s_psi)))
    return np.array(s)


def test_surface_start_has_no_reaching_phase(aero2):
    """Perfect model, no voltage limit, 0.1 / -0.2 rad off a moving reference: started on the
    surface, |s| stays below 5e-3 rad/s all along (measured 4.9e-4: the hold's departure
    from the continuous law); started at 0, s(0) = e' + lambda e = 0.914 rad/s and the
    reaching phase shows, |s| still 0.74 rad/s after 1 s (gamma = 0.004 N*m on J = 0.023
    kg*m^2 moves it by about 0.17 rad/s^2)."""
    params = aero2.with_values(V_max=math.inf)
    on_surface = _sliding_variables(params, "surface")
    assert on_surface[0] == pytest.approx(0.0, abs=1e-15) and on_surface.max() < 5e-3
    reaching = _sliding_variables(params, "zero")
    assert reaching[0] == pytest.approx(0.914, abs=1e-3) and reaching[500] > 0.5


def _lyapunov_along(run, params):
    c = params.m_h * params.l_cm**2
    m11 = params.Jp + c
    m22 = params.Jy + c * np.cos(run["theta"]) ** 2
    return 0.5 * (m11 * run["s_theta"] ** 2 + m22 * run["s_psi"] ** 2)


def _closed_loop(paper, h):
    gains = IPBSMCGains(lambda_theta=6.0, lambda_psi=6.0, lambda_i_theta=9.0, lambda_i_psi=9.0,
                        gamma_theta=0.05, gamma_psi=0.05, phi=0.5)
    case = ClosedLoopCase(plant=paper, gains=gains, duration=5.0, step=h,
                          reference_theta=Sinusoid(0.3, 0.2), reference_psi=Sinusoid(1.0, 0.1),
                          x0=(0.2, -0.3, 0.5, -0.5), integral_init="zero")
    run = simulate_closed_loop(case)
    v = _lyapunov_along(run, paper)
    rate = -(gains.gamma_theta * run["s_theta"] * np.tanh(run["s_theta"] / gains.phi)
             + gains.gamma_psi * run["s_psi"] * np.tanh(run["s_psi"] / gains.phi))
    # Mismatch between the sampled V' and the continuous-time prediction (trapezoid).
    mismatch = np.abs(np.diff(v) / h - 0.5 * (rate[1:] + rate[:-1])).max()
    return v, rate, mismatch


def test_lyapunov_decreases_along_trajectory(paper):
    """Simulated with the FMUs' sampled scheme (0.5 ms, paper set, no limit), starting off the
    surface, V(t_k) = 1/2 s^T M s never increases and loses most of its value in 5 s; its
    rate approaches -sum gamma_i s_i tanh(s_i/phi) at first order in h (the zero-order hold
    is the only departure from eq. 20)."""
    v, rate, mismatch = _closed_loop(paper, 0.0005)
    assert v[0] > 0.5
    assert np.all(np.diff(v) <= 1e-12 * v[:-1])
    assert v[-1] < 0.2 * v[0]
    _, _, mismatch_half = _closed_loop(paper, 0.00025)
    assert mismatch < 0.05 * np.abs(rate).max()
    assert 0.4 < mismatch_half / mismatch < 0.6


def test_the_laws_terms_sum_to_its_torques(aero2):
    """IPBSMCLaw.terms, the breakdown the claims study reports, is the law's eq. 17 term by
    term: the terms sum to the torques the law applies, at random states, with the passivity
    term on and off."""
    rng = np.random.default_rng(4)
    for passivity in (True, False):
        law = IPBSMCLaw(aero2, IPBSMCGains(passivity_term=passivity, gamma_theta=0.007, phi=0.3))
        for _ in range(50):
            args = rng.uniform(-1, 1, 11)
            terms = law.terms(*args)
            tau = law.torques(*args)
            for axis in (0, 1):
                assert sum(t[axis] for t in terms.values()) == pytest.approx(tau[axis], abs=1e-15)
            if not passivity:
                assert terms["passivity"][1] == 0.0
