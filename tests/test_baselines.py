"""The baseline controllers (PID, LQR, SMC): their laws against hand-computed values, their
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
from cosim.master.observers import read_result_csv
from cosim.master.slave import FMUSlave
from fmu_src.baselines import LQRWeights, PIDController, PIDGains, SMCController, SMCGains, lqr_gain
from fmu_src.exceptions import ParameterError

BASELINES = ("PID", "LQR", "SMC")
TRACKING_BOUND = {"IPBSMC": 1e-4, "LQR": 1e-4, "SMC": 1e-4, "PID": 0.05}
"""rad, on the undisturbed scenario (the plant is the controller's model). IPBSMC, LQR and
SMC cancel the model: the sample-and-hold leaves about 1e-6 rad (measured 0.6e-6 to 4e-6),
so 1e-4 catches any real regression. The PID has only the gravity/stiffness feed-forward and
lags the moving reference (measured below 0.02 rad): for it the paper's 0.05 rad band."""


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


def test_pid_anti_windup_keeps_the_integral_bounded(aero2):
    """Pitch held 1 rad below its reference with a 2 V limit: the integral settles where the
    back-calculation balances Ki e, I* = G(r) - Kp e - tau_sat + Ki e T_t (from I' = 0 with
    the voltage saturated), while without it (T_t huge) it falls by Ki every second."""
    limited = aero2.with_values(V_max=2.0)
    gains = PIDGains()

    def run(tracking_time, seconds):
        pid = PIDController(limited, PIDGains(tracking_time=tracking_time))
        measured, ref = (0.0, 0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        state = pid.initial_state(measured, *ref)
        saturated = True
        for _ in range(int(seconds / 0.002)):
            out, state = pid.step(measured, *ref, state, 0.002)
            saturated &= abs(out.Vp_demand) > 2.0 and abs(out.Vp) == 2.0
        return state[0], out, saturated, pid
    i_10, out, saturated, pid = run(0.5, 10.0)
    assert saturated  # at every step
    tau_sat = pid.torques_of(out.Vp, out.Vy)[0]
    e = -1.0
    settled = pid.feedforward(1.0) - gains.kp_theta * e - tau_sat + gains.ki_theta * e * 0.5
    assert i_10 == pytest.approx(settled, rel=1e-6)
    wound_5, *_ = run(1e9, 5.0)
    wound_10, *_ = run(1e9, 10.0)
    assert wound_10 - wound_5 == pytest.approx(gains.ki_theta * e * 5.0, rel=1e-3)


def test_pid_derivative_filter_has_no_kick_and_follows_a_ramp(aero2):
    """The filter starts at the first error (no derivative kick: a pure D controller gives
    0 V at the first sample), and on an error ramp of 1 rad/s the derivative it uses settles
    at the zero-order-hold value N h / (1 - exp(-N h)) rad/s (1.051 for N = 50, h = 2 ms)."""
    only_d = PIDGains(kp_theta=0, ki_theta=0, kp_psi=0, ki_psi=0, kd_psi=0, kd_theta=1.0)
    # No feed-forward torque and no limit (no anti-windup action): the voltage is the D term.
    flat = aero2.with_values(K_sp=0.0, V_max=math.inf)
    pid = PIDController(flat, only_d)
    ref = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    state = pid.initial_state((0.3, 0.0, 0.0, 0.0), *ref)
    out, state = pid.step((0.3, 0.0, 0.0, 0.0), *ref, state, 0.002)
    assert out.Vp_demand == 0.0 and out.Vy_demand == 0.0
    h, n = 0.002, only_d.derivative_cutoff
    for k in range(1, 2000):
        out, state = pid.step((0.3 + h * k, 0.0, 0.0, 0.0), *ref, state, h)
    torque_p = pid.dynamics.torques(out.Vp_demand, out.Vy_demand)[0]  # = -kd * d
    assert -torque_p == pytest.approx(n * h / (1.0 - math.exp(-n * h)), rel=1e-9)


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
    """Exactly IPBSMC's inputs and outputs (names, causality, units), and a clean validation."""
    def interface(name):
        return {(v.name, v.causality, v.unit) for v in built_fmus[name].model_description.modelVariables
                if v.causality in ("input", "output")}
    for name in BASELINES:
        fmu = built_fmus[name]
        assert validate_fmu(str(fmu.path)) == [], name
        assert interface(name) == interface("IPBSMC"), name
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
    assert main(["run", "--scenario", "undisturbed", "--controller", controller, "--fmu-dir",
                 str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots"]) == 0
    columns, status = read_result_csv(out / "results.csv")
    assert status == "complete"
    for axis in ("theta", "psi"):
        error = np.max(np.abs(columns[axis] - columns[f"{axis}_ref"]))
        assert error < TRACKING_BOUND[controller], (controller, axis, error)
    values = json.loads((out / "metrics.json").read_text())["controller_values"]
    # The scenario's [controller] gains are IPBSMC's: a baseline runs with its own defaults.
    assert (values.get("lambda_theta") == 3.0) if controller == "IPBSMC" else values == {}


def test_gains_file_for_a_baseline(fmu_dir, tmp_path):
    gains = tmp_path / "pid.toml"
    gains.write_text("[controller]\nkp_theta = 0.2\n")
    out = tmp_path / "out"
    assert main(["run", "--scenario", "undisturbed", "--controller", "PID", "--gains", str(gains),
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots",
                 "--step", "0.002"]) == 0
    assert json.loads((out / "metrics.json").read_text())["controller_values"] == {"kp_theta": 0.2}
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nlambda_theta = 3.0\n")  # an IPBSMC gain: PID has none
    assert main(["run", "--scenario", "undisturbed", "--controller", "PID", "--gains", str(bad),
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress"]) == 2


def test_compare_gives_every_controller_the_same_runs(fmu_dir):
    """The fairness of compare: for every controller the same noise level (calibrated on
    IPBSMC), the same seeds and the same plant draws."""
    import argparse

    from cosim.compare.comparison import plan_case
    from cosim.master.system import DEFAULT_SYSTEM
    args = argparse.Namespace(duration=1.0, gains="tuned", system=DEFAULT_SYSTEM,
                              fmu_dir=fmu_dir, seeds=3)
    for case in ("disturbed", "mismatch"):
        plans = {c: plan_case(case, c, args)[1] for c in ("IPBSMC", *BASELINES)}
        reference = [(t.values, t.disturbance_std, t.scenario.disturbance.seed,
                      t.scenario.plant_values) for t in plans["IPBSMC"]]
        assert len(reference) == 3 and reference[0][1] is not None
        for controller, tasks in plans.items():
            assert [(t.values, t.disturbance_std, t.scenario.disturbance.seed,
                     t.scenario.plant_values) for t in tasks] == reference, controller
        if case == "mismatch":
            assert len({t.scenario.plant_values["Jp"] for t in plans["PID"]}) == 3


def test_compare_end_to_end(fmu_dir, tmp_path, capsys):
    """Every controller, every case, two seeds, a short scenario: the table, the CSV with
    one row per case and controller, and the overlay plots; the same noise for all."""
    out = tmp_path / "compare"
    assert main(["compare", "--seeds", "2", "--duration", "1.0", "--gains", "tuned",
                 "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                 "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "| mismatch | SMC | 2/2 |" in printed
    rows = (out / "compare.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 4
    for case in ("undisturbed", "disturbed", "mismatch"):
        for axis in ("theta", "psi"):
            assert (out / f"overlay_{case}_{axis}.png").stat().st_size > 0
    assert (out / "compare.md").read_text().startswith("| scenario | controller |")
