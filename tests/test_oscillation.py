"""The limit-cycle detector (cosim/report/oscillation.py): a synthetic oscillation recovered
through noise and quantisation, fed in chunks or whole; the error of a healthy run
(slow reference error, white noise, quantisation steps, a start transient, a burst) below
the margin rule's threshold; and the shipped disturbed scenario through the FMUs, quiet at
the nominal plant and on a limit cycle at 0.5 s of rotor lag."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cosim.master.runner import run_scenario
from cosim.report.metrics import RunMetrics, flatten
from cosim.report.oscillation import WINDOW, Oscillation
from cosim.scenarios.scenario import load_scenario
from cosim.studies.margins import MAX_OSCILLATION, MarginCriteria

H = 0.002
YAW_COUNT = 2 * math.pi / 4096  # rad, one yaw encoder count


def detect(t: np.ndarray, e: np.ndarray, steady_from: float = 10.0, chunk: int | None = None,
           h: float = H) -> dict[str, float]:
    tracker = Oscillation(h, steady_from)
    step = chunk or len(t)
    for begin in range(0, len(t), step):
        tracker.add(t[begin:begin + step], e[begin:begin + step])
    return tracker.result()


def quantised(x: np.ndarray) -> np.ndarray:
    return np.round(x / YAW_COUNT) * YAW_COUNT


@pytest.mark.parametrize("frequency", [0.3, 0.45, 1.0, 4.0])
def test_a_sinusoid_through_noise_and_quantisation_is_recovered(frequency):
    """10 mrad (6.5 yaw counts) at `frequency` Hz on a 30 mrad, 0.05 Hz tracking error, with
    white noise of one count and quantised to counts, 30 s judged from 10 s: the amplitude
    within 5 %, the frequency within 0.5 % (measured: 0.3 to 1.3 % and 0.01 %, the noise
    lowering the envelope's 20th percentile); fed in chunks of 250 or 7 steps or at once,
    the same figures (the filter's state and the decimation carry across chunks)."""
    rng = np.random.default_rng(4)
    t = np.arange(15_000) * H
    e = quantised(0.01 * np.sin(2 * np.pi * frequency * t + 1.0)
                  + 0.03 * np.sin(2 * np.pi * 0.05 * t) + YAW_COUNT * rng.standard_normal(len(t)))
    whole = detect(t, e)
    assert all(type(v) is float for v in whole.values())  # runs.csv writes them with repr
    assert whole["oscillation_amplitude"] == pytest.approx(0.01, rel=0.05)
    assert whole["oscillation_frequency"] == pytest.approx(2 * np.pi * frequency, rel=0.005)
    for chunk in (250, 7):
        chunked = detect(t, e, chunk=chunk)
        for key, value in whole.items():
            assert chunked[key] == pytest.approx(value, rel=1e-12), (chunk, key)


def test_the_sample_time_does_not_change_the_figures():
    """The same 6 mrad oscillation at 0.7 Hz sampled every 1, 5, 20 and 50 ms (a record at
    25 Hz, or at 20 Hz for 50 ms): the same amplitude and frequency to 1 %."""
    for h in (0.001, 0.005, 0.02, 0.05):
        t = np.arange(int(round(30.0 / h))) * h
        found = detect(t, 0.006 * np.cos(2 * np.pi * 0.7 * t), h=h)
        assert found["oscillation_amplitude"] == pytest.approx(0.006, rel=0.01), h
        assert found["oscillation_frequency"] == pytest.approx(2 * np.pi * 0.7, rel=0.01), h


def healthy_errors() -> dict[str, np.ndarray]:
    """What a healthy run's error holds, each alone, 30 s at 2 ms."""
    rng = np.random.default_rng(5)
    t = np.arange(15_000) * H
    reference = 0.8 * np.sin(2 * np.pi * 0.05 * t)
    return {
        # the slow tracking error of a 0.05 Hz reference, with a harmonic
        "slow": 0.03 * np.sin(2 * np.pi * 0.05 * t) + 0.01 * np.sin(2 * np.pi * 0.1 * t + 0.4),
        "white noise of 3 counts": 3 * YAW_COUNT * rng.standard_normal(len(t)),
        # the error a quantised angle leaves on a slow reference: a sawtooth of one count
        "quantisation steps": quantised(reference) - reference,
        # a step of 4 counts in the steady window, held (an axis stuck by friction)
        "steps of counts": (np.where(t >= 15.0, 4 * YAW_COUNT, 0.0)
                            + np.where(t >= 22.0, -YAW_COUNT, 0.0)),
        # a 0.1 rad start decaying with a little ringing, over before the steady window
        "start transient": 0.1 * np.exp(-2.0 * t) * np.cos(3.0 * t),
        # 40 mrad of ringing at 0.5 Hz that decays within 3 s of the window's start
        "burst": np.where(t >= 10.0, 0.04 * np.exp(-(t - 10.0)) * np.sin(np.pi * t), 0.0),
    }


@pytest.mark.parametrize("name", list(healthy_errors()))
def test_a_healthy_error_is_below_the_threshold(name):
    """Each is under a third of the margin rule's threshold (10 mrad; measured 0.003 to 0.43
    mrad): the band-pass takes the slow error away (1/256 at 0.05 Hz), noise and steps
    spread over the band, and what lasts under 80 % of the window is not sustained."""
    t = np.arange(15_000) * H
    found = detect(t, healthy_errors()[name])
    assert 0.0 <= found["oscillation_amplitude"] < MAX_OSCILLATION / 3, found


def test_memory_is_bounded_and_a_stationary_oscillation_gives_one_figure_at_any_length():
    """The record is the last 20 s of the steady window (500 samples at 25 Hz) for a 30 s
    run and a 300 s one; a stationary oscillation gives the same figure in both."""
    figures, sizes = [], []
    for duration in (30.0, 300.0):
        t = np.arange(int(round(duration / H))) * H
        tracker = Oscillation(H, 10.0)
        for begin in range(0, len(t), 250):
            part = t[begin:begin + 250]
            tracker.add(part, 0.02 * np.sin(2 * np.pi * 0.45 * part))
        figures.append(tracker.result()["oscillation_amplitude"])
        sizes.append(tracker.ring.size)
    assert sizes == [int(WINDOW * 25)] * 2
    assert figures[0] == pytest.approx(figures[1], rel=1e-3)


def test_without_a_judged_window_or_with_nan_the_figures_are_nan():
    t = np.arange(3000) * H
    e = 0.01 * np.sin(2 * np.pi * 0.45 * t)
    assert all(math.isnan(v) for v in detect(t, e, steady_from=10.0).values())  # ends at 6 s
    assert all(math.isnan(v) for v in detect(t, np.where(t > 3.0, np.nan, e), 2.0).values())


# --- the shipped disturbed scenario through the FMUs, shortened ---------------------------


@pytest.fixture(scope="module")
def short_runs(fmu_dir):
    """``disturbed`` cut to 12 s, judged from 6 s: the nominal plant and a rotor lag of 0.5 s
    (the controller's model has none) at the nominal plant's noise level."""
    base = load_scenario("disturbed")
    base = base.with_changes(duration=12.0, metrics=replace(base.metrics, steady_state_from=6.0))
    out = {}
    for label, tau in (("nominal", None), ("lag 0.5 s", 0.5)):
        scenario = base if tau is None else base.with_changes(
            plant_values={**base.plant_values, "tau_rotor": tau},
            disturbance=replace(base.disturbance, std=out["nominal"][1]))
        metrics = RunMetrics(scenario.step, scenario.plant_parameters().V_max,
                             scenario.metrics.settling_band, scenario.metrics.steady_state_from)
        result = run_scenario(scenario, fmu_dir=fmu_dir, progress=False, sinks=[metrics],
                              keep_columns=False)
        assert result.complete, result.error
        out[label] = (flatten(metrics.result()), result.disturbance_std)
    return {label: metrics for label, (metrics, _) in out.items()}


def test_the_nominal_run_is_quiet_and_the_lagged_one_oscillates(short_runs):
    """Nominal: both axes well under the threshold (measured 0.7 and 1.2 mrad). At 0.5 s of
    lag the yaw loop is past its phase margin: yaw on a limit cycle at its crossover, above
    the 0.05 Hz reference and under 1 Hz (measured 73 mrad at 2.8 rad/s with the gains of
    3e72bc0, 2.1 rad/s with gains tuned since), several times the threshold. With a bound
    and a saturation share wide enough to leave them out (the gains tuned since ride the
    limit there too), the rule calls the first a pass and the second oscillating."""
    quiet, lagged = short_runs["nominal"], short_runs["lag 0.5 s"]
    for axis in ("theta", "psi"):
        assert quiet[f"{axis}.oscillation_amplitude"] < MAX_OSCILLATION / 3, quiet
    assert lagged["psi.oscillation_amplitude"] > 3 * MAX_OSCILLATION, lagged
    assert 2 * np.pi * 0.2 < lagged["psi.oscillation_frequency"] < 2 * np.pi * 1.0, lagged
    lenient = MarginCriteria(bound=0.5, max_saturated_fraction=1.0)
    assert lenient.verdict("complete", quiet) == "pass"
    assert lenient.verdict("complete", lagged) == "oscillating"
