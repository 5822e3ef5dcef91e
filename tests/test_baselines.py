"""The baseline controllers (PID, LQR, SMC): their laws against hand-computed values, the
rules every controller shares (the same voltages on the reference, one anti-windup), their
FMUs against IPBSMC's interface, tracking, and ``python -m cosim compare`` end to end."""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.cli import main
from cosim.master.results_file import read_result_csv
from cosim.master.slave import FMUSlave
from fmu_src.baselines import (LQRController, LQRWeights, PIDController, PIDGains, SMCController,
                               SMCGains, lqr_gain)
from fmu_src.control import ControlOutput, IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.exceptions import ParameterError
from fmu_src.plant import Aero2Plant, initial_state

BASELINES = ("PID", "LQR", "SMC")
INTEGRATING = ("IPBSMC", "PID", "LQR")
TRACKING_BOUND = {"IPBSMC": 1e-4, "LQR": 1e-4, "SMC": 1e-4, "PID": 1e-4}
"""rad, on the undisturbed scenario (the plant is the controller's model). Every controller
has the model's feed-forward along the reference (IPBSMC and SMC in their equivalent
control, PID and LQR by reference_feedforward): the sample-and-hold leaves about 1e-6 rad
(measured 0.6e-6 to 6e-6), so 1e-4 catches any real regression."""


def _controller(name, model, **options):
    """One of the controllers on ``model``, default gains but ``options``."""
    if name == "IPBSMC":
        return IPBSMCController(IPBSMCLaw(model, IPBSMCGains(**options)))
    if name == "PID":
        return PIDController(model, PIDGains(**options))
    if name == "LQR":
        return LQRController(model, LQRWeights(**options))
    return SMCController(model, SMCGains(**options))


def _rates(name, controller, out):
    """What the integrals of ``controller`` advance by per second, unsaturated."""
    if name == "PID":
        return (controller.gains.ki_theta * out.e_theta, controller.gains.ki_psi * out.e_psi)
    return (out.e_theta, out.e_psi)


def _no_anti_windup(monkeypatch):
    """Disable the anti-windup of every controller: no step counts as saturated."""
    monkeypatch.setattr(ControlOutput, "saturated", property(lambda self: False))


# --- the laws ------------------------------------------------------------------------------

def test_lqr_gain_of_a_triple_integrator_is_butterworth(aero2):
    """One axis reduced to J q'' = u (J = 1, no damping, stiffness or coupling) with the
    error integral as a state, Q = diag(1, 0, 0) on (int e, e, e'), R = 1: the optimal loop
    has the third-order Butterworth poles, s^3 + 2 s^2 + 2 s + 1, so K = (1, 2, 2) by hand."""
    simple = aero2.with_values(Jp=1.0, Jy=1.0, Dp=0.0, Dy=0.0, K_sp=0.0, D_t=1.0, Kpp=1.0,
                               Kyy=1.0, Kpy=0.0, Kyp=0.0)
    weights = LQRWeights(q_theta=0.0, q_psi=0.0, q_theta_dot=0.0, q_psi_dot=0.0,
                         q_int_theta=1.0, q_int_psi=1.0, r=1.0)
    k = np.array(lqr_gain(simple, weights))
    # Columns: e_theta, e_psi, e_theta', e_psi', int e_theta, int e_psi.
    np.testing.assert_allclose(k, [[2, 0, 2, 0, 1, 0], [0, 2, 0, 2, 0, 1]], atol=1e-9)


def test_lqr_refuses_weights_without_a_stabilising_solution(aero2):
    """Q = 0: nothing asks the integrals (open-loop poles at 0) to converge."""
    zero = LQRWeights(**{name: 0.0 for name in ("q_theta", "q_psi", "q_theta_dot", "q_psi_dot",
                                                "q_int_theta", "q_int_psi")})
    with pytest.raises(ParameterError, match="LQR"):
        lqr_gain(aero2, zero)


def _random_states(seed, count=6):
    """(measured, reference_theta, reference_psi, integrals) at ``count`` random instants."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (tuple(rng.uniform(-0.4, 0.4, 4)), tuple(rng.uniform(-0.5, 0.5, 3)),
               tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-0.05, 0.05, 2)))


def test_pid_derivative_acts_on_the_rate_input(aero2):
    """The D term is Kd (theta_dot - r') from the rate inputs, with no state of its own: a
    pure D controller (no feed-forward torque, no limit) asks for exactly
    (D_t Lambda)^-1 (-Kd e') whatever the angles were before, from the first sample on."""
    only_d = PIDGains(kp_theta=0, ki_theta=0, kp_psi=0, ki_psi=0, kd_theta=0.2, kd_psi=0.3,
                      reference_feedforward=False)
    pid = PIDController(aero2.with_values(K_sp=0.0, V_max=math.inf), only_d)
    ref_theta, ref_psi = (0.1, 0.4, 0.0), (-0.2, -0.5, 0.0)
    state = pid.initial_state((0.0, 0.0, 0.0, 0.0), ref_theta, ref_psi)
    assert state == (0.0, 0.0)
    for theta, psi in ((0.3, -1.0), (-0.2, 0.7)):  # angles jump: no derivative kick
        out, _ = pid.step((theta, psi, 1.5, 2.0), ref_theta, ref_psi, state, 0.002)
        assert (out.Vp_demand, out.Vy_demand) == pid.demand(-0.2 * (1.5 - 0.4), -0.3 * (2.0 + 0.5))


@pytest.mark.parametrize("name", ["PID", "LQR"])
def test_reference_feedforward_off_is_the_law_without_it(aero2, paper, name):
    """reference_feedforward = false gives, bit for bit at random states, the law with the
    gravity/stiffness feed-forward G(r) alone, written out here: PID tau = G(r) - (Kp e + I +
    Kd e'), the PID's law before the option (its D term now on the rate input); LQR
    u = (D_t Lambda)^-1 (G(r), 0) - K x. True adds (D_t Lambda)^-1 (M(r) r'' + C(r, r') r' +
    F r'), on the aero2 and on the paper's set (where C acts)."""
    for params in (aero2, paper):
        on, off = _controller(name, params), _controller(name, params, reference_feedforward=False)
        d = off.dynamics
        for measured, ref_t, ref_p, state in _random_states(4):
            out, _ = off.step(measured, ref_t, ref_p, state, 0.002)
            e = [measured[i] - r for i, r in ((0, ref_t[0]), (1, ref_p[0]), (2, ref_t[1]), (3, ref_p[1]))]
            gravity = d.gravity_torque * math.cos(ref_t[0]) + params.K_sp * math.sin(ref_t[0])
            if name == "PID":
                g = off.gains
                expected = off.demand(gravity - (g.kp_theta * e[0] + state[0] + g.kd_theta * e[2]),
                                      -(g.kp_psi * e[1] + state[1] + g.kd_psi * e[3]))
            else:
                ff = off.demand(gravity, 0.0)
                x = (*e, *state)
                expected = tuple(f - sum(k * v for k, v in zip(row, x)) for f, row in zip(ff, off.gain))
            assert (out.Vp_demand, out.Vy_demand) == expected
            # On: the demand differs by the voltages of the reference's motion exactly.
            c_sc = d.coupling_inertia * math.sin(ref_t[0]) * math.cos(ref_t[0])
            jp, jy = d.inertia(ref_t[0])
            motion = off.demand(jp * ref_t[2] + c_sc * ref_p[1] ** 2 + params.Dp * ref_t[1],
                                jy * ref_p[2] - 2 * c_sc * ref_p[1] * ref_t[1] + params.Dy * ref_p[1])
            with_ff, _ = on.step(measured, ref_t, ref_p, state, 0.002)
            assert with_ff.Vp_demand - out.Vp_demand == pytest.approx(motion[0], rel=1e-9, abs=1e-12)
            assert with_ff.Vy_demand - out.Vy_demand == pytest.approx(motion[1], rel=1e-9, abs=1e-12)


def test_lqr_feedforward_on_is_the_law_it_had(aero2):
    """On the aero2 set without its pitch-dependent yaw inertia (Jy_pitch = 0 and m_h l_cm^2
    = 0: no Coriolis term; the next test has it) the LQR with reference_feedforward (default)
    is, bit for bit, the law it had before the option: u = (D_t Lambda)^-1 (M(r) r'' + F r' +
    G(r)) - K x."""
    aero2 = aero2.with_values(Jy_pitch=0.0)
    lqr = LQRController(aero2, LQRWeights())
    i_pp, i_py, i_yp, i_yy = lqr.inverse
    for measured, ref_t, ref_p, state in _random_states(5):
        out, _ = lqr.step(measured, ref_t, ref_p, state, 0.002)
        jp, jy = lqr.dynamics.inertia(ref_t[0])
        gravity = (lqr.dynamics.gravity_torque * math.cos(ref_t[0])
                   + aero2.K_sp * math.sin(ref_t[0]))
        tau_p = jp * ref_t[2] + aero2.Dp * ref_t[1] + gravity
        tau_y = jy * ref_p[2] + aero2.Dy * ref_p[1]
        ff = (i_pp * tau_p + i_py * tau_y, i_yp * tau_p + i_yy * tau_y)
        x = (measured[0] - ref_t[0], measured[1] - ref_p[0], measured[2] - ref_t[1],
             measured[3] - ref_p[1], *state)
        assert (out.Vp_demand, out.Vy_demand) == tuple(
            f - sum(k * v for k, v in zip(row, x)) for f, row in zip(ff, lqr.gain))


@pytest.mark.parametrize("set_name", ["aero2", "paper"])
def test_every_controller_asks_the_same_voltages_on_the_reference(request, set_name):
    """With the plant exactly on the reference (q = r, q' = r') and no integral, IPBSMC, SMC
    (equivalent control), PID and LQR (reference feed-forward) ask for the same voltages:
    the model's inverse dynamics along r, whose accelerations are r''. The paper's set has
    m_h l_cm^2 > 0, so the Coriolis term is part of it there."""
    params = request.getfixturevalue(set_name).with_values(V_max=math.inf)
    d = _controller("PID", params).dynamics
    for _, ref_t, ref_p, _ in _random_states(6):
        on_reference = (ref_t[0], ref_p[0], ref_t[1], ref_p[1])
        demands = {}
        for name in ("IPBSMC", "SMC", "PID", "LQR"):
            ctrl = _controller(name, params)
            out, _ = ctrl.step(on_reference, ref_t, ref_p, (0.0, 0.0) if name != "SMC" else (), 0.002)
            demands[name] = (out.Vp_demand, out.Vy_demand)
        for name, demand in demands.items():
            assert demand == pytest.approx(demands["IPBSMC"], rel=1e-12, abs=1e-12), name
        accelerations = d.accelerations(ref_t[0], ref_t[1], ref_p[1], *d.torques(*demands["PID"]))
        assert accelerations == pytest.approx((ref_t[2], ref_p[2]), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", INTEGRATING)
def test_integrals_held_while_saturated_and_advanced_by_h_rate_otherwise(aero2, name):
    """Conditional integration, the same rule for IPBSMC, PID and LQR. Pitch held 1 rad below
    its reference with a 2 V limit: every step saturates and the integrals stay where they
    started for 10 s (the anti-windup equilibrium; without it they would grow by h e per
    step, 10 rad*s). Without the limit, each step advances them by h times their rate
    (h e; h Ki e for the PID), exactly."""
    measured, ref = (0.0, 0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ctrl = _controller(name, aero2.with_values(V_max=2.0))
    start = state = ctrl.initial_state(measured, *ref)
    for _ in range(5000):
        out, state = ctrl.step(measured, *ref, state, 0.002)
        assert out.saturated and abs(out.Vp_demand) > 2.0 and abs(out.Vp) == 2.0
    assert state == start
    free = _controller(name, aero2.with_values(V_max=math.inf))
    state = free.initial_state(measured, *ref)
    for k in range(50):
        moving = (0.01 * k, -0.02 * k, 0.1, -0.1)
        out, after = free.step(moving, *ref, state, 0.002)
        assert not out.saturated
        assert after == tuple(i + 0.002 * r for i, r in zip(state, _rates(name, free, out)))
        state = after


def _step_response(name, params, target, seconds=15.0, h=0.002):
    """From rest, a constant reference ``target`` (theta, psi): the angles and whether each
    step saturated."""
    ctrl = _controller(name, params)
    plant = Aero2Plant(params)
    x = initial_state()
    ref = ((target[0], 0.0, 0.0), (target[1], 0.0, 0.0))
    state = ctrl.initial_state(x[:4], *ref)
    angles, saturated = [], []
    for _ in range(int(round(seconds / h))):
        out, state = ctrl.step(x[:4], *ref, state, h)
        x = plant.step(x, out.Vp, out.Vy, 0.0, 0.0, h)
        angles.append(x[:2])
        saturated.append(out.saturated)
    return np.array(angles), np.array(saturated)


@pytest.mark.parametrize("name", INTEGRATING)
def test_leaving_saturation_without_windup_overshoot(aero2, monkeypatch, name):
    """A step to (0.3, 1.0) rad from rest with a 6 V limit saturates at first, leaves
    saturation within 5 s and is within 0.01 rad of the reference after 15 s (the PID's
    slow integral pole, -0.2 1/s, is the last to settle); the same controller with its
    anti-windup disabled (its integrals wound up while saturated) overshoots at least three
    times as much (measured largest overshoot of either axis: IPBSMC none against 0.084 rad,
    PID 0.026 against 0.34, LQR 0.10 against 1.04, the LQR then cycling in saturation)."""
    limited, target = aero2.with_values(V_max=6.0), np.array([0.3, 1.0])
    angles, saturated = _step_response(name, limited, target)
    assert saturated[0] and not saturated[int(5.0 / 0.002):].any()
    assert np.abs(angles[-1] - target).max() < 0.01
    overshoot = (angles - target).max()
    _no_anti_windup(monkeypatch)
    wound, _ = _step_response(name, limited, target)
    assert (wound - target).max() > 3 * max(overshoot, 0.01)


def test_linearised_model_is_the_jacobian_of_the_dynamics(aero2):
    """A and B of the LQR against central differences of Aero2Dynamics at level flight,
    thrust coupling included."""
    from fmu_src.baselines import linearised_model
    from fmu_src.dynamics import Aero2Dynamics

    d = Aero2Dynamics(aero2)
    a, b = (np.array(m) for m in linearised_model(aero2))

    def f(x, u):  # (theta, psi, theta', psi') -> derivatives; integrals follow e
        dx = d.derivatives((*x, 0.0, 0.0), *u)[:4]
        return np.array([*dx, x[0], x[1]])

    eps = 1e-6
    x0, u0 = np.zeros(4), np.zeros(2)
    for i in range(4):
        step = np.eye(4)[i] * eps
        np.testing.assert_allclose((f(x0 + step, u0) - f(x0 - step, u0)) / (2 * eps), a[:, i], atol=1e-8)
    for j in range(2):
        step = np.eye(2)[j] * eps
        np.testing.assert_allclose((f(x0, u0 + step) - f(x0, u0 - step)) / (2 * eps), b[:, j], atol=1e-8)


def test_smc_has_no_passivity_term(paper):
    """On the paper's set (m_h l_cm^2 > 0, so M' = -2 c sin cos theta' != 0), SMC's yaw
    torque differs from the IPBSMC law with lambda_i = 0 by exactly the passivity term
    -1/2 M'_yaw s_psi, and the pitch torque not at all."""
    from fmu_src.baselines import _SMCLaw
    from fmu_src.control import IPBSMCGains, IPBSMCLaw
    gains = IPBSMCGains(lambda_i_theta=0.0, lambda_i_psi=0.0)
    args = (0.3, 0.5, -0.4, 0.02, -0.03, 0.1, 0.2, 0.0, 0.0, 0.15, 0.25)
    ipbsmc = IPBSMCLaw(paper, gains).torques(*args)
    smc = _SMCLaw(paper, gains).torques(*args)
    d = IPBSMCLaw(paper, gains).dynamics
    m_yaw_dot = -2.0 * d.coupling_inertia * math.sin(0.3) * math.cos(0.3) * 0.5
    assert m_yaw_dot != 0.0
    assert smc[0] == ipbsmc[0]
    assert smc[1] - ipbsmc[1] == pytest.approx(0.5 * m_yaw_dot * 0.25, rel=1e-12)


def test_smc_surface_has_no_integral(aero2):
    smc = SMCController(aero2, SMCGains(lambda_theta=2.0, lambda_psi=3.0))
    out, state = smc.step((0.1, -0.2, 0.5, 0.25), (0.0, 0.1, 0.0), (0.0, -0.5, 0.0), (), 0.002)
    assert state == ()
    assert out.s_theta == pytest.approx((0.5 - 0.1) + 2.0 * 0.1)
    assert out.s_psi == pytest.approx((0.25 + 0.5) + 3.0 * -0.2)


# --- the FMUs ------------------------------------------------------------------------------

def test_fmus_validate_with_ipbsmc_interface(built_fmus):
    """Exactly IPBSMC's inputs and outputs (names, causality, units), but for IPBSMC's own
    Lyapunov diagnostics (outputs no shipped system connects), and a clean validation."""
    def interface(name):
        return {(v.name, v.causality, v.unit) for v in built_fmus[name].model_description.modelVariables
                if v.causality in ("input", "output")}
    diagnostics = {("lyapunov_V", "output", "J"), ("lyapunov_V_dot", "output", "W"),
                   ("reaching_rate", "output", "W")}
    assert diagnostics <= interface("IPBSMC")
    for name in BASELINES:
        fmu = built_fmus[name]
        assert validate_fmu(str(fmu.path)) == [], name
        assert interface(name) == interface("IPBSMC") - diagnostics, name
        cs = ET.fromstring(zipfile.ZipFile(fmu.path).read("modelDescription.xml")).find("CoSimulation")
        assert cs.get("canGetAndSetFMUstate") == "true"


def test_lqr_fmu_computes_k_from_its_own_parameters(built_fmus):
    """The Butterworth case set through FMI parameters: K read back from the FMU's locals."""
    slave = FMUSlave(built_fmus["LQR"].path, "LQR")
    try:
        slave.set_start_values({"Jp": 1.0, "Jy": 1.0, "Dp": 0.0, "Dy": 0.0, "K_sp": 0.0,
                                "D_t": 1.0, "Kpp": 1.0, "Kyy": 1.0, "Kpy": 0.0, "Kyp": 0.0,
                                "q_theta": 0.0, "q_psi": 0.0, "q_theta_dot": 0.0,
                                "q_psi_dot": 0.0, "q_int_theta": 1.0, "q_int_psi": 1.0, "r": 1.0})
        slave.initialize(0.0, 1.0)
        k = slave.get_values(["K_Vp_e_theta", "K_Vp_e_theta_dot", "K_Vp_e_int_theta", "K_Vy_e_psi"])
    finally:
        slave.terminate()
        slave.free()
    assert list(k.values()) == pytest.approx([2.0, 2.0, 1.0, 2.0])


@pytest.mark.parametrize("controller", ["IPBSMC", *BASELINES])
def test_each_controller_tracks_the_undisturbed_scenario(fmu_dir, tmp_path, controller):
    out = tmp_path / controller
    assert main(["run", "--scenario", "verify_undisturbed", "--controller", controller, "--fmu-dir",
                 str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots"]) == 0
    columns, status = read_result_csv(out / "verify_undisturbed" / "results.csv")
    assert status == "complete"
    for axis in ("theta", "psi"):
        error = np.max(np.abs(columns[axis] - columns[f"{axis}_ref"]))
        assert error < TRACKING_BOUND[controller], (controller, axis, error)
    values = json.loads((out / "verify_undisturbed" / "metrics.json").read_text())["controller_values"]
    # The scenario's [controller] gains are IPBSMC's: a baseline runs with its own defaults.
    assert (values.get("lambda_theta") == 3.0) if controller == "IPBSMC" else values == {}


def test_gains_file_for_a_baseline(fmu_dir, tmp_path):
    gains = tmp_path / "pid.toml"
    gains.write_text("[controller]\nkp_theta = 0.2\n")
    out = tmp_path / "out"
    assert main(["run", "--scenario", "undisturbed", "--controller", "PID", "--gains", str(gains),
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots",
                 "--step", "0.002"]) == 0
    summary = json.loads((out / "undisturbed" / "metrics.json").read_text())
    assert summary["controller_values"] == {"kp_theta": 0.2}
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nlambda_theta = 3.0\n")  # an IPBSMC gain: PID has none
    assert main(["run", "--scenario", "undisturbed", "--controller", "PID", "--gains", str(bad),
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress"]) == 2
