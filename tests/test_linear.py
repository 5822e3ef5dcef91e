"""The linear analysis (``python -m cosim linear``, cosim/analysis): margins against a loop
computed by hand, the linear model against the nonlinear maps it is taken of and against a
simulation of the loop, the prediction against the co-simulation at a rotor lag of 0.5 s,
and the command end to end."""
from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest

from cosim.analysis.linearise import linearise
from cosim.analysis.loop import operating_point, simulate
from cosim.analysis.parts import linear_plant, sampled_loop
from cosim.analysis.margins import frequency_grid, frequency_response, loop_margins
from cosim.analysis.summary import analyse
from cosim.cli import main
from cosim.master.runner import run_scenario
from cosim.scenarios.scenario import load_scenario
from fmu_src.estimation import levant_step
from fmu_src.reference import Sinusoid

K, A = 4.0, 1.0
"""L(s) = K / (s (s + A)): crossover w^2 sqrt(w^2 + A^2) = K, phase margin atan(A / w)."""


LAB_GAINS = {"lambda_theta": 2.89, "lambda_psi": 3.757, "lambda_i_theta": 2.0,
             "lambda_i_psi": 6.722, "gamma_theta": 0.007465, "gamma_psi": 0.008912,
             "phi": 0.6758, "integral_init": "surface"}
"""IPBSMC's gains of the lab scenarios when docs/linear.md was written (tuned on realistic,
10 s): the checks of a prediction are made with them, so that a retuning of the shipped
scenarios moves the lag at which a margin is near zero, not the test."""


def _lab(**plant_values):
    base = load_scenario("undisturbed")
    return base.with_changes(plant_values={**base.plant_values, **plant_values},
                             controller_values=LAB_GAINS)


def _dominant_frequency(time, signal):
    """rad/s of the largest peak of the Hann-windowed, 16x zero-padded spectrum of
    ``signal`` after a quadratic trend is taken out, above 1 rad/s (the references' 0.31
    rad/s tracking error lies below)."""
    x = signal - np.polyval(np.polyfit(time, signal, 2), time)
    size = 16 * len(x)
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x)), size))
    omega = 2 * np.pi * np.fft.rfftfreq(size, time[1] - time[0])
    spectrum[omega < 1.0] = 0.0
    return omega[np.argmax(spectrum)]


def test_margins_of_a_second_order_loop_against_the_closed_form():
    """Continuous: the crossover and phase margin in closed form, no phase crossover. The
    ZOH-discretised loop at h = 10 ms lags by about w h / 2 more; with a delay of n samples
    added, |L| is unchanged and the phase margin falls by exactly w n h, the delay margin by
    n h."""
    w_c = math.sqrt((-A**2 + math.sqrt(A**4 + 4 * K**2)) / 2)
    pm = math.degrees(math.atan(A / w_c))
    loop = ct.tf([K], [1.0, A, 0.0])
    m = loop_margins(frequency_response(loop, frequency_grid(0.0, highest=1e3)))
    assert m.crossover_rad_s == pytest.approx(w_c, rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / w_c, rel=1e-6)
    assert m.gain_margin_db == math.inf and m.phase_crossovers == ()

    h = 0.01
    sampled = ct.c2d(loop, h, "zoh")
    omega = frequency_grid(h)
    md = loop_margins(frequency_response(sampled, omega))
    assert md.crossover_rad_s == pytest.approx(w_c, rel=0.01)
    assert md.phase_margin_deg == pytest.approx(pm - math.degrees(w_c * h / 2), abs=0.05)
    assert math.isfinite(md.gain_margin_db) and md.gain_margin_db > 20
    for n in (1, 5):
        delay = ct.tf([1.0], [1.0] + [0.0] * n, h)  # z^-n
        delayed = loop_margins(frequency_response(sampled * delay, omega))
        assert delayed.crossover_rad_s == pytest.approx(md.crossover_rad_s, rel=1e-9)
        assert delayed.phase_margin_deg == pytest.approx(
            md.phase_margin_deg - math.degrees(md.crossover_rad_s * n * h), abs=1e-6)
        assert delayed.delay_margin_s == pytest.approx(md.delay_margin_s - n * h, abs=1e-9)


def test_the_linear_model_is_the_first_order_of_the_nonlinear_one_step_map():
    """The lab loop on exact encoders without friction, at its operating point: the closed
    loop's A (states in the order of the loop's flat state, checked by name) against the
    nonlinear map of a small perturbation; Levant's differentiator stays in its sliding band
    at this size, where the plain Jacobian (amplitude 0) is its exact linearisation."""
    scenario = _lab()
    loop = sampled_loop(scenario, plant=linear_plant(scenario.plant_parameters()))
    point = operating_point(loop)
    closed = linearise(loop, point, (1e-7, 1e-7)).closed_loop()
    assert closed.state_labels[:len(loop.memory_names) + 6][-1].endswith(loop.memory_names[-1])
    assert closed.nstates == sum(loop.sizes)
    rng = np.random.default_rng(5)
    for _ in range(3):
        delta = 1e-8 * rng.standard_normal(closed.nstates) * np.maximum(1.0, np.abs(point.state))
        moved = loop.closed_loop_map(point.state + delta) - point.state
        linear = closed.A @ delta
        # Each state to 1e-4 of its own change or 1e-5 of the largest (Vp is a small
        # difference of two large torque shares).
        np.testing.assert_allclose(moved, linear, rtol=1e-4, atol=1e-5 * np.abs(linear).max())


def test_levant_is_linearised_by_its_secant_at_one_encoder_count():
    """With the default amplitude the estimator block's response to a jump of one count in
    the encoder angle is the implicit step's own response to that jump, exactly (the step
    is odd about the operating point), and far from its plain Jacobian (the backward
    difference, 1 / h per rad)."""
    scenario = _lab()
    analysis = analyse(scenario)
    count = 2 * math.pi / scenario.plant_parameters().counts_yaw
    assert analysis.amplitude[1] == pytest.approx(count)
    estimator = analysis.linear.controller.syslist[0]
    column = estimator.D[:, estimator.input_labels.index("psi_enc")]
    z0, z1 = analysis.loop.split(analysis.point.state)[1][2:]
    psi = analysis.point.state[1]
    _, z1_moved = levant_step(z0, z1, psi + count, analysis.loop.estimator.big_l_psi,
                              analysis.loop.h)
    rate_row = estimator.output_labels.index("psi_dot_est")
    assert column[rate_row] * count == pytest.approx(z1_moved - z1, rel=1e-9)
    assert column[rate_row] < 0.01 / analysis.loop.h


@pytest.mark.parametrize("axis", [0, 1])
def test_closed_loop_step_response_matches_a_nonlinear_simulation(axis):
    """A torque step of 2e-4 N*m on one axis at the plant input, from the operating point:
    the linear closed loop against the nonlinear loop (the same code stepped as the
    co-simulation steps it, exact encoders, no friction) over 3 s, both angles."""
    scenario = _lab()
    plant = linear_plant(scenario.plant_parameters())
    loop = sampled_loop(scenario, plant=plant)
    point = operating_point(loop)
    closed = linearise(loop, point, (1e-7, 1e-7)).closed_loop()
    steps = 1500
    torque = np.zeros((steps, 2))
    torque[:, axis] = 2e-4
    references = tuple(Sinusoid(offset=r[0]) for r in loop.reference)
    run = simulate(loop, point.state[:6], references, steps, torque)
    moved = np.array([run["theta_true"], run["psi_true"]]) - point.state[:2, None]
    linear = ct.forced_response(closed, np.arange(steps) * loop.h, torque.T).outputs
    # Within 1 % of the pushed axis' excursion on both axes (the other axis moves only
    # through the second-order Coriolis terms, which the linear model has not).
    excursion = np.max(np.abs(moved[axis]))
    assert excursion > 1e-4
    assert np.max(np.abs(moved - linear)) <= 0.01 * excursion


def test_the_direct_simulation_is_the_co_simulation(fmu_dir):
    """:func:`cosim.analysis.loop.simulate` against the FMUs on the lab scenario (encoders,
    friction, the moving references), 2 s: the nonlinear side of the checks above is the
    product's loop."""
    scenario = load_scenario("undisturbed").with_changes(duration=2.0)
    columns = run_scenario(scenario, fmu_dir=fmu_dir, progress=False).columns
    run = simulate(sampled_loop(scenario), (0.0,) * 6,
                   (scenario.reference_theta, scenario.reference_psi), scenario.steps)
    for name in ("theta_true", "psi_true", "psi_dot_true", "Vp", "Vy", "psi_rate"):
        np.testing.assert_allclose(run[name], columns[name], rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(run["psi_dot_est"], columns["psi_dot"], rtol=0, atol=1e-12)


def test_command_delays_enter_as_shift_registers():
    """A command delay of 2 samples (and one of the measurements) keeps each crossover and
    lowers its phase margin by w_c 2 h; the model gains the delays' histories as states."""
    nominal = analyse(_lab())
    h = nominal.loop.h
    for field in ("delay_command", "delay_measurement"):
        delayed = analyse(_lab(**{field: 2 * h}))
        assert sum(delayed.loop.sizes) > sum(nominal.loop.sizes)
        for axis, m in nominal.margins.items():
            d = delayed.margins[axis]
            assert d.crossover_rad_s == pytest.approx(m.crossover_rad_s, rel=1e-4)
            assert d.phase_margin_deg == pytest.approx(
                m.phase_margin_deg - math.degrees(m.crossover_rad_s * 2 * h), abs=0.01)


def test_a_rotor_lag_of_half_a_second_predicts_the_yaw_limit_cycle(fmu_dir):
    """At tau_rotor = 0.5 s the linear yaw loop has no phase margin left and the discrete
    closed loop is unstable; the co-simulation of that scenario (encoders, friction and
    all) oscillates in yaw in its steady window, at the predicted crossover within 20 %."""
    scenario = _lab(tau_rotor=0.5)
    analysis = analyse(scenario)
    yaw = analysis.margins["psi"]
    assert yaw.phase_margin_deg < 2.0 and not analysis.stable
    assert analysis.margins["theta"].phase_margin_deg > 5.0
    columns = run_scenario(scenario, fmu_dir=fmu_dir, progress=False).columns
    steady = columns["time"] >= scenario.metrics.steady_state_from
    error = (columns["psi_true"] - columns["psi_ref"])[steady]
    frequency = _dominant_frequency(columns["time"][steady], error)
    assert frequency == pytest.approx(yaw.crossover_rad_s, rel=0.2)
    assert np.ptp(error) / 2 > 0.02  # an oscillation, not the encoders' steps


def test_linear_command_writes_its_figures(tmp_path, capsys):
    assert main(["linear", "--scenario", "undisturbed", "--out", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "phase margin" in out and "stable" in out
    data = json.loads((tmp_path / "linear.json").read_text())
    for axis in ("theta", "psi"):
        for key in ("phase_margin_deg", "gain_margin_db", "delay_margin_s", "crossover_rad_s"):
            assert math.isfinite(data[axis][key]), (axis, key)
        assert data[axis]["phase_margin_deg"] > 0.0
    assert data["stable"] is True and 0.99 < data["spectral_radius"] < 1.0
    assert data["sample_time_s"] == 0.002 and data["operating_point"]["theta_rad"] == 0.25
    assert any("Levant" in text for text in data["assumptions"])
    for name in ("bode.png", "nyquist.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_linear_command_refuses_a_user_mistake_in_one_line(tmp_path, capsys):
    shipped = load_scenario("undisturbed").source.read_text()
    no_method = tmp_path / "no_method.toml"
    no_method.write_text(shipped.replace('method = "levant"', ""))
    signed = tmp_path / "signed.toml"
    signed.write_text(shipped.replace('integral_init = "surface"', "use_sign = true"))
    for argv, needle in ((["--scenario", "nosuch"], "unknown scenario 'nosuch'"),
                         (["--scenario", "undisturbed", "--controller", "MPC"],
                          "--controller 'MPC'"),
                         (["--scenario", str(no_method)], "estimator.method"),
                         (["--scenario", str(signed)], "use_sign"),
                         (["--scenario", "undisturbed", "--levant-amplitude", "-1"],
                          "--levant-amplitude")):
        assert main(["linear", *argv, "--out", str(tmp_path / "out")]) == 2, argv
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and err.startswith("error:") and needle in err, err
    assert not (tmp_path / "out" / "linear.json").exists()


def test_the_command_knows_the_analysis_controllers():
    """The command checks --controller against the project's controllers without importing
    the analysis (python-control: seconds of every command's start); they must be the
    analysis' own."""
    from cosim.analysis.parts import CONTROLLERS as ANALYSED
    from cosim.scenarios.controllers import CONTROLLERS

    assert set(ANALYSED) == set(CONTROLLERS)
