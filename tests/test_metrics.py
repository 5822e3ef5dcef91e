"""Metrics of a run against hand-computed values: judged on the true state, chattering, the
disturbance's size against gamma, and the noise statistic a disturbance scale refers to."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.master.runner import RunResult
from cosim.report.metrics import (METRIC_NAMES, HighPassPower, Overshoot, SlidingMetrics, flatten,
                                  run_metrics)
from cosim.report.oscillation import Oscillation
from cosim.report.summary import disturbance_report
from cosim.scenarios.scenario import load_scenario
from fmu_src.noise import lag_std_ratio, scale_base

H = 0.002


def power_above(v, h, frequency):
    tracker = HighPassPower(h, frequency)
    tracker.add(np.asarray(v, dtype=float))
    return tracker.value


def first_overshoot(e):
    tracker = Overshoot()
    tracker.add(np.asarray(e, dtype=float))
    return tracker.value


def sliding_metrics(s, rate_error, h, boundary_layer):
    tracker = SlidingMetrics(h, boundary_layer)
    tracker.add(s, rate_error)
    return tracker.result()


def _times(n: int) -> np.ndarray:
    return np.arange(n) * H


def _butterworth_gain_squared(frequency: float, h: float, cutoff: float = 10.0, order: int = 4):
    """|H|^2 of a digital Butterworth high-pass made by the bilinear transform, by hand:
    1 / (1 + (tan(pi fc h) / tan(pi f h))^(2 order))."""
    return 1.0 / (1.0 + (math.tan(math.pi * cutoff * h) / math.tan(math.pi * frequency * h)) ** (2 * order))


@pytest.mark.parametrize("frequency", [50.0, 20.0, 3.0])
def test_power_above_10hz_of_a_sinusoid(frequency):
    """A 1.5 V sinusoid on a 2 V mean has mean square 1.5^2 / 2 = 1.125 V^2 around its mean:
    after the 10 Hz high-pass, 1.125 |H(f)|^2 (0.999998 at 50 Hz, 0.952 at 20 Hz, 1.3e-10 at
    3 Hz). The mean gives nothing (the filter starts at rest on the first sample); the
    start-up transient is under 1 % of 20 s."""
    v = 1.5 * np.sin(2 * math.pi * frequency * _times(10_000)) + 2.0
    expected = 1.125 * _butterworth_gain_squared(frequency, H)
    assert power_above(v, H, 10.0) == pytest.approx(expected, rel=1e-2, abs=1e-4)


def test_power_above_of_a_constant_is_zero_and_of_the_nyquist_alternation_is_its_power():
    """The gain is 0 at DC and exactly 1 at the Nyquist frequency (250 Hz at 2 ms), where
    alternating +-1 V has mean square 1 V^2; above a Nyquist below 10 Hz there is nothing
    to measure (nan)."""
    assert power_above(np.full(500, 3.0), H, 10.0) == pytest.approx(0.0, abs=1e-20)
    v = np.where(np.arange(5000) % 2 == 0, 1.0, -1.0)
    assert power_above(v, H, 10.0) == pytest.approx(1.0, rel=1e-2)
    assert math.isnan(power_above(v, 0.06, 10.0))


def test_overshoot_is_the_first_lobe_past_the_reference():
    """e from 0.1 down through 0 to -0.03, back to 0.01, then a late -0.05: the overshoot is
    the first lobe's 0.03, not the late excursion; an error that never crosses has none."""
    e = np.array([0.1, 0.05, 0.0, -0.02, -0.03, -0.01, 0.01, 0.0, -0.05])
    assert first_overshoot(e) == pytest.approx(0.03)
    assert first_overshoot(np.array([0.1, 0.05, 0.01])) == 0.0
    assert first_overshoot(np.array([-0.1, 0.02, -0.01])) == pytest.approx(0.02)


def test_sign_changes_through_an_exact_zero_count():
    s = np.array([0.2, 0.0, -0.1, 0.0, 0.3])
    assert sliding_metrics(s, None, H, 0.15)["s_sign_changes_per_s"] == pytest.approx(2 / (5 * H))


def test_sliding_metrics_by_hand():
    """s = [0.2, -0.1, -0.3, 0.05, 0.01] over 5 steps of 2 ms: 2 sign changes in 0.01 s is
    200 per second; |s| < phi = 0.15 in 3 of 5 steps; rate errors 0.3 and -0.4: RMS
    sqrt((0.09 + 0.16) / 2) = 0.35355."""
    s = np.array([0.2, -0.1, -0.3, 0.05, 0.01])
    out = sliding_metrics(s, np.array([0.3, -0.4]), H, 0.15)
    assert out["s_sign_changes_per_s"] == pytest.approx(200.0)
    assert out["boundary_layer_fraction"] == pytest.approx(0.6)
    assert out["rate_error_rms"] == pytest.approx(math.sqrt(0.125))
    assert math.isnan(sliding_metrics(s, None, H, math.nan)["boundary_layer_fraction"])


def _columns(n: int = 1000) -> dict[str, np.ndarray]:
    t = _times(n)
    true = 0.01 * np.sin(t)
    return {"time": t, "theta_ref": np.zeros(n), "psi_ref": np.zeros(n),
            "theta_true": true, "psi_true": -true,
            "theta": np.round(true / 0.005) * 0.005, "psi": np.round(-true / 0.005) * 0.005,
            "theta_dot": 0.01 * np.cos(t) + 0.001, "psi_dot": -0.01 * np.cos(t),
            "theta_dot_true": 0.01 * np.cos(t), "psi_dot_true": -0.01 * np.cos(t),
            "s_theta": np.sin(50 * t), "s_psi": np.zeros(n),
            "Vp": np.ones(n), "Vy": np.zeros(n)}


def test_tracking_is_judged_on_the_true_angle_and_the_measured_one_is_beside_it():
    columns = _columns()
    m = run_metrics(columns, H, 24.0, 0.05, 0.0, boundary_layer=0.5)
    true_rmse = float(np.sqrt(np.mean(columns["theta_true"] ** 2)))
    measured_rmse = float(np.sqrt(np.mean(columns["theta"] ** 2)))
    assert m["theta"]["rmse"] == pytest.approx(true_rmse, rel=1e-12)
    assert m["theta_measured"]["rmse"] == pytest.approx(measured_rmse, rel=1e-12)
    assert m["theta"]["rmse"] != m["theta_measured"]["rmse"]
    assert m["theta"]["rate_error_rms"] == pytest.approx(0.001, rel=1e-9)
    assert m["psi"]["rate_error_rms"] == 0.0
    assert list(flatten(m)) == list(METRIC_NAMES)


def test_without_true_outputs_the_measured_angle_is_used():
    columns = {k: v for k, v in _columns().items() if not k.endswith("_true")}
    m = run_metrics(columns, H, 24.0, 0.05, 0.0)
    assert m["theta"]["rmse"] == m["theta_measured"]["rmse"]
    assert math.isnan(m["theta"]["rate_error_rms"])
    assert math.isnan(m["theta"]["boundary_layer_fraction"])  # no phi given


def test_scale_base_rms_and_peak():
    v = np.array([3.0, -4.0, 0.0, 0.0])
    assert scale_base(v, "rms") == pytest.approx(2.5)  # sqrt(25 / 4)
    assert scale_base(v, "peak") == pytest.approx(4.0 / 3.0)  # 3 sigma = the peak
    with pytest.raises(ValueError, match="relative_to"):
        scale_base(v, "mean")


def test_lag_std_ratio_against_a_simulation():
    """Held white noise (0.1 s hold) through the rotors' 0.165 s lag, simulated exactly at
    1 ms for 20,000 holds: its std over the input's matches the closed form (0.50007) to
    the sampling spread of the estimate; without a lag the ratio is 1. By hand: alpha = exp(-0.1 / 0.165) = 0.5455, m1 = 0.7501, m2 = 0.5795, var ratio 0.2501."""
    rng = np.random.default_rng(3)
    hold, tau, dt = 0.1, 0.165, 0.001
    u = np.repeat(rng.standard_normal(20_000), int(round(hold / dt)))
    decay = math.exp(-dt / tau)
    y = np.empty_like(u)
    level = 0.0
    for i, value in enumerate(u):  # the exact discretisation of y' = (u - y) / tau
        level = decay * level + (1.0 - decay) * value
        y[i] = level
    measured = np.std(y[5000:]) / np.std(u[5000:])
    assert lag_std_ratio(hold, tau) == pytest.approx(0.50007, abs=1e-5)
    assert measured == pytest.approx(lag_std_ratio(hold, tau), rel=0.02)
    assert lag_std_ratio(hold, 0.0) == 1.0


def test_disturbance_report_against_gamma():
    """aero2_hifi (D_t = 0.16743 m, Kpp 0.00321, Kpy 0.00137, Kyp -0.00319, Kyy 0.0061 N/V,
    rotor lag 0.165 s), 4 V on each motor held 0.1 s: after the lag (x 0.50007) the pitch
    torque std is 0.50007 * 0.16743 * 4 * hypot(0.00321, 0.00137) = 1.1689e-3 N*m, 0.292 of
    gamma = 0.004; gamma's voltage equivalent 0.004 / (0.16743 * 0.00321) = 7.44 V on pitch
    and 0.004 / (0.16743 * 0.0061) = 3.92 V on yaw."""
    scenario = load_scenario("strong_disturbance")
    result = RunResult(scenario, {"time": np.zeros(1)}, {}, True, disturbance_std=(4.0, 4.0),
                       switching={"gamma_theta": 0.004, "gamma_psi": 0.004})
    report = disturbance_report(result)
    assert report["rotor_lag_std_ratio"] == pytest.approx(0.50007, abs=1e-5)
    assert report["theta"]["torque_std_Nm"] == pytest.approx(1.1689e-3, rel=1e-3)
    assert report["theta"]["torque_std_over_gamma"] == pytest.approx(0.292, rel=2e-3)
    assert report["theta"]["gamma_voltage_equivalent_V"] == pytest.approx(7.44, rel=1e-3)
    assert report["psi"]["gamma_voltage_equivalent_V"] == pytest.approx(3.92, rel=2e-3)
    assert report["given_as"] == "std" and report["calibrated_on"] is None
    no_gamma = RunResult(scenario, {"time": np.zeros(1)}, {}, True, disturbance_std=(4.0, 4.0))
    assert math.isnan(disturbance_report(no_gamma)["theta"]["torque_std_over_gamma"])


def _run_like_columns(n: int = 3001) -> dict[str, np.ndarray]:
    """A run's columns with every feature the summed metrics carry across a chunk's end:
    an error that leaves and re-enters the settling band, overshoots, s crossing zero
    through exact zeros, saturation, noise."""
    rng = np.random.default_rng(7)
    t = _times(n)
    e = 0.2 * np.exp(-t) * np.cos(3 * t) + 0.002 * rng.standard_normal(n)
    s = np.round(np.sin(40 * t), 1)
    v = np.clip(30 * np.sin(2 * t) + rng.standard_normal(n), -24, 24)
    return {"time": t, "theta_ref": np.zeros(n), "psi_ref": 0.1 * t,
            "theta_true": e, "psi_true": 0.1 * t - e, "theta": e + 0.001, "psi": 0.1 * t - e,
            "theta_dot": np.gradient(e, H), "psi_dot": -np.gradient(e, H),
            "theta_dot_true": np.gradient(e, H) + 0.01, "psi_dot_true": -np.gradient(e, H),
            "s_theta": s, "s_psi": -s, "Vp": v, "Vy": -0.5 * v}


def _reference(columns, h, v_max, band, steady_from, phi):
    """The metrics of whole arrays, written with numpy on the run at once (the expressions
    the metrics had before they were summed chunk by chunk), independent of RunMetrics."""
    t = columns["time"]
    out = {}
    for axis in ("theta", "psi"):
        e = columns[f"{axis}_true"] - columns[f"{axis}_ref"]
        abs_e = np.abs(e)
        outside = np.nonzero(abs_e > band)[0]
        settling = (t[0] if not len(outside) else math.nan if outside[-1] == len(e) - 1
                    else t[outside[-1] + 1])
        coarse = np.nonzero(abs_e > 0.1)[0]  # the paper's hardware band, 0.1 rad
        settling_100mrad = (t[0] if not len(coarse) else math.nan if coarse[-1] == len(e) - 1
                            else t[coarse[-1] + 1])
        sign = np.sign(e[0]) or 1.0
        past = -sign * e
        crossed = np.nonzero(past > 0)[0]
        overshoot = 0.0
        if len(crossed):
            lobe = past[crossed[0]:]
            back = np.nonzero(lobe <= 0)[0]
            overshoot = np.max(lobe[:back[0]] if len(back) else lobe)
        s = columns[f"s_{axis}"]
        signs = np.sign(s[s != 0])
        rate_error = columns[f"{axis}_dot"] - columns[f"{axis}_dot_true"]
        whole = Oscillation(h, steady_from)  # the detector's own tests: test_oscillation.py
        whole.add(t, e)
        out[axis] = {**whole.result(), "rmse": np.sqrt(np.mean(e * e)), "iae": np.sum(abs_e) * h,
                     "ise": np.sum(e * e) * h, "itae": np.sum(t * abs_e) * h,
                     "max_abs_error": np.max(abs_e),
                     "steady_state_band": np.max(abs_e[t >= steady_from]),
                     "settling_time": settling, "overshoot": overshoot,
                     "steady_state_band_4s": np.max(abs_e[t >= 4.0]),
                     "settling_time_100mrad": settling_100mrad,
                     "s_sign_changes_per_s": np.count_nonzero(signs[1:] * signs[:-1] < 0) / (len(s) * h),
                     "boundary_layer_fraction": np.mean(np.abs(s) < phi),
                     "rate_error_rms": np.sqrt(np.mean(rate_error**2))}
    for volt in ("Vp", "Vy"):
        v = columns[volt]
        from scipy.signal import butter, sosfilt, sosfilt_zi
        sos = butter(4, 10.0, "highpass", fs=1 / h, output="sos")
        high, _ = sosfilt(sos, v, zi=sosfilt_zi(sos) * v[0])
        out[volt] = {"peak_abs": np.max(np.abs(v)), "effort": np.sum(v * v) * h,
                     "total_variation": np.sum(np.abs(np.diff(v))),
                     "saturated_fraction": np.mean(np.abs(v) >= 0.999 * v_max),
                     "saturated_fraction_steady": np.mean(np.abs(v[t >= steady_from]) >= 0.999 * v_max),
                     "power_above_10hz": np.mean(high * high)}
    return out


@pytest.mark.parametrize("chunk", [1, 7, 250, 1000, 5000])
def test_metrics_summed_chunk_by_chunk_equal_those_of_the_whole_run(chunk):
    """Fed in chunks of any size, the summed metrics are those of the whole run computed at
    once with numpy (to the rounding of sums taken in another order); the oscillation of the
    true error is that of the detector fed the whole run; the steady window's saturated
    share counts the steps from 2 s only."""
    from cosim.master.recording import Layout
    from cosim.report.metrics import RunMetrics

    columns = _run_like_columns()
    reference = _reference(columns, H, 24.0, 0.05, 2.0, 0.35)
    summed = RunMetrics(H, 24.0, 0.05, 2.0, late_from=4.0)
    summed.start(Layout(list(columns), {}, len(columns["time"]), 0.0, H, {"phi": 0.35}))
    for begin in range(0, len(columns["time"]), chunk):
        summed.add({k: v[begin:begin + chunk] for k, v in columns.items()})
    got = summed.result()
    for group, values in reference.items():
        for key, value in values.items():
            assert got[group][key] == pytest.approx(float(value), rel=1e-10, abs=1e-15), (group, key)
    assert 0 < got["theta"]["settling_time"] < 6.0 and got["theta"]["overshoot"] > 0
    assert 0 < got["theta"]["settling_time_100mrad"] < got["theta"]["settling_time"]
    assert 0 < got["Vp"]["saturated_fraction_steady"] != got["Vp"]["saturated_fraction"]
    e = columns["theta_true"]
    assert summed.late_error()["theta"] == pytest.approx(np.max(np.abs(e[columns["time"] >= 4.0])))
    if chunk >= len(columns["time"]):  # one chunk: exactly the in-memory entry point
        assert got == run_metrics(columns, H, 24.0, 0.05, 2.0, boundary_layer=0.35)


@pytest.mark.parametrize("chunk", [1, 250])
def test_a_run_that_went_to_nan_reports_nan_maxima(chunk):
    """A run whose error and voltage become nan part-way (a plant that diverged): max |e|,
    the steady-state band and peak |V| are nan, as np.max of the whole run is, never the
    maximum of the chunks before it."""
    from cosim.master.recording import Layout
    from cosim.report.metrics import RunMetrics

    columns = _run_like_columns()
    for name in ("theta_true", "Vp"):
        columns[name] = columns[name].copy()
        columns[name][2500:] = np.nan
    summed = RunMetrics(H, 24.0, 0.05, 2.0)
    summed.start(Layout(list(columns), {}, len(columns["time"]), 0.0, H, {"phi": 0.35}))
    for begin in range(0, len(columns["time"]), chunk):
        summed.add({k: v[begin:begin + chunk] for k, v in columns.items()})
    got = summed.result()
    for group, key in (("theta", "max_abs_error"), ("theta", "steady_state_band"),
                       ("Vp", "peak_abs"), ("theta", "rmse")):
        assert math.isnan(got[group][key]), (group, key)
    assert not math.isnan(got["psi"]["max_abs_error"])
