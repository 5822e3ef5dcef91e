"""IPBSMC's Lyapunov diagnostics (issue 14, item 4): V = 1/2 s^T M s and the rate the law
gives it, by hand, then through the FMU: on its own model the measured V' is that rate
while the error is reached; under lab conditions the estimator breaks the identity."""
from __future__ import annotations

import math

import numpy as np

from cosim.cli import main
from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR
from fmu_src.control import IPBSMCGains, IPBSMCLaw


def test_lyapunov_function_by_hand(aero2):
    """aero2 at theta = 0.3 rad, s = (0.2, -0.1) rad/s, gamma = 0.004, phi = 0.05:
    V = 1/2 (0.0232 * 0.04 + (0.0238 - 0.0219 sin^2 0.3) * 0.01) = 5.73437e-4 J; the rate
    -0.004 (0.2 tanh(4) + 0.1 tanh(2)) = -0.004 (0.199866 + 0.096403) = -1.185074e-3 W."""
    law = IPBSMCLaw(aero2, IPBSMCGains(gamma_theta=0.004, gamma_psi=0.004, phi=0.05))
    value, rate = law.lyapunov(0.3, 0.2, -0.1)
    yaw_inertia = 0.0238 - 0.0219 * math.sin(0.3) ** 2
    assert abs(value - 0.5 * (0.0232 * 0.04 + yaw_inertia * 0.01)) < 1e-18
    assert abs(value - 5.73437e-4) < 1e-9
    assert abs(rate + 1.185074e-3) < 1e-9


def _run(tmp_path, fmu_dir, name, text):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", "--scenario", str(path), "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-progress", "--plot-lyapunov"]) == 0
    columns, status = read_result_csv(out / name / "results.csv")
    assert status == "complete" and (out / name / "lyapunov.png").stat().st_size > 0
    return columns


def test_on_its_own_model_the_measured_rate_is_the_laws(fmu_dir, tmp_path):
    """verify_undisturbed (the plant is the model, exact rates) started 0.1 rad off with the
    integral at 0: a reaching phase. While V > 1e-5 J the rate V' measured over each 2 ms
    step is -sum gamma s tanh(s/phi) to 1 % (median; measured 0.1-0.6 %), and V falls at
    every step."""
    text = (SCENARIO_DIR / "verify_undisturbed.toml").read_text()
    text = text.replace("phi = 0.05 ", 'integral_init = "zero"\nphi = 0.05 ', 1)
    text = text.replace("[plant] ", "[plant]\ntheta_0 = 0.1\npsi_0 = -0.1\n", 1)
    c = _run(tmp_path, fmu_dir, "verify_undisturbed", text)
    reaching = (c["lyapunov_V"] > 1e-5) & (c["time"] > 0)
    assert reaching.sum() > 500
    v_dot, rate = c["lyapunov_V_dot"][reaching], c["reaching_rate"][reaching]
    assert np.median(np.abs(v_dot - rate) / np.abs(rate)) < 0.01
    assert np.all(v_dot < 0)
    assert np.median(c["lyapunov_V"][c["time"] > 5.0]) < 1e-8  # on the surface: V -> 0


def test_under_lab_conditions_the_estimator_breaks_the_identity(fmu_dir, tmp_path):
    """The undisturbed lab scenario (encoder-derived rates through Levant's differentiator,
    rotor lag and friction the model lacks): where the model's V falls below 1e-8 J (test
    above), V here stays at a median over 1e-6 J after 5 s (measured 6.9e-6 with the gains
    tuned on the plant with static yaw friction, 4.6e-4 with the earlier, gentler ones): s
    is held away from 0."""
    c = _run(tmp_path, fmu_dir, "undisturbed", (SCENARIO_DIR / "undisturbed.toml").read_text())
    assert np.median(c["lyapunov_V"][c["time"] > 5.0]) > 1e-6


def test_the_measured_rate_is_over_the_time_since_the_last_evaluation(fmu_dir):
    """Through FMI with steps of 2 ms then 5 ms: V' is (V(t) - V(t_prev)) / (t - t_prev),
    0 at the first doStep (the initialisation's instant again)."""
    from cosim.master.slave import FMUSlave, real_array, vr_array

    slave = FMUSlave(fmu_dir / "IPBSMC.fmu", "IPBSMC")
    inputs = vr_array([slave.variables[n].value_reference for n in ("theta", "theta_dot")])
    try:
        slave.set_start_values({"theta": 0.1, "psi": -0.1, "theta_dot": 0.2,
                                "integral_init": "zero"})
        slave.initialize(0.0, 1.0)
        history = []
        for t, h in ((0.0, 0.002), (0.002, 0.005), (0.007, 0.005)):
            slave.set_reals(inputs, real_array([0.1 - 2 * t, 0.2 - 10 * t]))
            slave.do_step(t, h)
            history.append((t, *slave.get_values(["lyapunov_V", "lyapunov_V_dot"]).values()))
        assert history[0][2] == 0.0
        for (t0, v0, _), (t1, v1, rate) in zip(history, history[1:]):
            assert math.isclose(rate, (v1 - v0) / (t1 - t0), rel_tol=1e-12)
    finally:
        slave.terminate()
        slave.free()
