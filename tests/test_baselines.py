"""The baseline controllers (PID, LQR, SMC): their laws against hand-computed values, their
FMUs against IPBSMC's interface, tracking, and ``python -m cosim compare`` end to end."""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.cli import main
from cosim.observers import read_result_csv
from cosim.slave import FMUSlave
from fmu_src.baselines import (LQRWeights, PIDController, PIDGains, SMCController, SMCGains,
                               lqr_gain)
from fmu_src.exceptions import ParameterError

BASELINES = ("PID", "LQR", "SMC")
TRACKING_BOUND = 0.05
"""rad: the paper's steady-state band. IPBSMC, LQR and SMC cancel the model and stay near
1e-6 rad; PID has only the gravity/stiffness feed-forward and lags the moving reference by
about 0.016 rad on yaw (measured): the bound must hold for a practitioner's PID too."""


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("baseline_fmus")
    assert main(["build", "--out", str(out)]) == 0
    return out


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
    """Pitch held 1 rad below its reference with a 2 V limit: the integral settles where
    the back-calculation balances Ki e (bounded), while without it (T_t huge) it grows by
    Ki e every second."""
    limited = aero2.with_values(V_max=2.0)

    def integral_after(tracking_time, seconds):
        pid = PIDController(limited, PIDGains(tracking_time=tracking_time))
        measured, ref = (0.0, 0.0, 0.0, 0.0), ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        state = pid.initial_state(measured, *ref)
        for _ in range(int(seconds / 0.002)):
            out, state = pid.step(measured, *ref, state, 0.002)
        return state[0], out
    i_5, out = integral_after(0.5, 5.0)
    i_10, _ = integral_after(0.5, 10.0)
    wound_5, _ = integral_after(1e9, 5.0)
    wound_10, _ = integral_after(1e9, 10.0)
    assert abs(out.Vp_demand) > 2.0 and abs(out.Vp) == 2.0  # saturated throughout
    assert abs(i_10 - i_5) < 1e-4 * abs(wound_10)  # settled (time constant T_t = 0.5 s)
    gains = PIDGains()
    assert wound_10 - wound_5 == pytest.approx(-gains.ki_theta * 1.0 * 5.0, rel=1e-3)
    assert abs(i_10) < 0.2 * abs(wound_10)


def test_pid_derivative_filter_has_no_kick_and_follows_a_ramp(aero2):
    """The filter starts at the first error (no derivative kick), and on a ramp of the error
    at 1 rad/s its derivative estimate approaches 1 rad/s."""
    pid = PIDController(aero2, PIDGains(kp_theta=0, ki_theta=0, kp_psi=0, ki_psi=0))
    ref = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    state = pid.initial_state((0.3, 0.0, 0.0, 0.0), *ref)
    out, _ = pid.step((0.3, 0.0, 0.0, 0.0), *ref, state, 0.002)
    assert out.Vp == pytest.approx(PIDController(aero2, PIDGains(kp_theta=0, ki_theta=0, kd_theta=0,
                                                                 kp_psi=0, ki_psi=0, kd_psi=0)
                                   ).step((0.3, 0, 0, 0), *ref, state, 0.002)[0].Vp)
    for k in range(1, 1000):
        theta = 0.3 + 0.002 * k
        out, state = pid.step((theta, 0.0, 0.0, 0.0), *ref, state, 0.002)
    n = PIDGains().derivative_cutoff
    assert n * ((0.3 + 0.002 * 999) - state[2]) == pytest.approx(1.0, rel=0.05)


def test_smc_surface_has_no_integral(aero2):
    smc = SMCController(aero2, SMCGains(lambda_theta=2.0, lambda_psi=3.0))
    out, state = smc.step((0.1, -0.2, 0.5, 0.25), (0.0, 0.1, 0.0), (0.0, -0.5, 0.0), (), 0.002)
    assert state == ()
    assert out.s_theta == pytest.approx((0.5 - 0.1) + 2.0 * 0.1)
    assert out.s_psi == pytest.approx((0.25 + 0.5) + 3.0 * -0.2)


# --- the FMUs ------------------------------------------------------------------------------

def test_fmus_validate_with_ipbsmc_interface(built_fmus):
    ipbsmc = built_fmus["IPBSMC"].model_description.modelVariables
    inputs = {(v.name, v.unit) for v in ipbsmc if v.causality == "input"}
    common = {(v.name, v.unit) for v in ipbsmc if v.causality == "output"} - {("s_theta", "rad/s"),
                                                                            ("s_psi", "rad/s")}
    for name in BASELINES:
        fmu = built_fmus[name]
        assert validate_fmu(str(fmu.path)) == [], name
        variables = fmu.model_description.modelVariables
        assert {(v.name, v.unit) for v in variables if v.causality == "input"} == inputs, name
        outputs = {(v.name, v.unit) for v in variables if v.causality == "output"}
        assert common <= outputs and outputs - common <= {("s_theta", "rad/s"), ("s_psi", "rad/s")}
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
        assert error < TRACKING_BOUND, (controller, axis, error)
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
