"""The Aero 2's sensors: encoder quantization and the rate channels derived from the
encoders (fmu_src/sensing.py), in the library and in the plant slave."""
from __future__ import annotations

import math

import pytest

from fmu_src.parameters import PlantParameters
from fmu_src.sensing import Aero2Sensors, quantize
from plant_fmu.aero2plant_slave import Aero2Plant as PlantSlave

Q_PITCH = 2 * math.pi / 2880
Q_YAW = 2 * math.pi / 4096


def test_quantization():
    """Encoders round to the nearest count: 2880 counts/rev gives 2.18e-3 rad steps."""
    assert quantize(0.3, 2880) == pytest.approx(round(0.3 / Q_PITCH) * Q_PITCH, abs=1e-15)
    assert abs(quantize(0.3, 2880) - 0.3) <= Q_PITCH / 2
    assert quantize(0.3, 0) == 0.3


def test_without_a_window_the_rates_are_exact_and_the_angles_quantized(aero2_hifi):
    sensors = Aero2Sensors(aero2_hifi.with_values(rate_window=0.0))
    measured = sensors.measure((0.3, -1.0, 0.25, -0.5, 0.0, 0.0), 0.0)
    assert measured == (quantize(0.3, 2880), quantize(-1.0, 4096), 0.25, -0.5)
    assert sensors.history == ()


def test_rate_channel_is_the_count_difference_over_the_window():
    """theta = 0.5 t, yaw = -0.2 t, 10 ms window, 2 ms samples. By hand at t = 0.1 s: pitch
    counts round(0.05 / q) = 23 and, 10 ms before, round(0.045 / q) = 21: (23 - 21) q / 0.01 s
    = 0.436 rad/s (true 0.5); yaw round(-0.02 / q) = -13 and round(-0.018 / q) = -12:
    -0.153 rad/s (true -0.2)."""
    sensors = Aero2Sensors(PlantParameters(counts_pitch=2880, counts_yaw=4096, rate_window=0.01))
    h = 0.002
    for k in range(51):
        t = k * h
        measured = sensors.measure((0.5 * t, -0.2 * t, 0.5, -0.2, 0.0, 0.0), t)
    assert measured[0] == pytest.approx(23 * Q_PITCH, abs=1e-15)
    assert measured[2] == pytest.approx(2 * Q_PITCH / 0.01, rel=1e-9)
    assert measured[2] == pytest.approx(0.436, abs=1e-3)
    assert measured[3] == pytest.approx(-1 * Q_YAW / 0.01, rel=1e-9)


def test_rate_channel_resolution_delay_and_history():
    """Exact angles (no counts): the channel is the mean rate over the window, so it lags a
    ramp in the rate by half the window; the history holds one window of samples."""
    window, h, accel = 0.01, 0.002, 3.0
    sensors = Aero2Sensors(PlantParameters(rate_window=window))
    first = sensors.measure((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    assert first[2:] == (0.0, 0.0)  # at rest before the run
    for k in range(1, 200):
        t = k * h
        theta, rate = 0.5 * accel * t * t, accel * t
        measured = sensors.measure((theta, 0.0, rate, 0.0, 0.0, 0.0), t)
        assert len(sensors.history) <= 3 * (round(window / h) + 1)
    assert measured[2] == pytest.approx(accel * (t - window / 2), rel=1e-9)


def test_rate_channel_before_one_window_uses_the_motion_before_the_run():
    """At rest at t = 0, moved by 4 and 2 mrad at 4 ms: the base is the board's reading
    one window before the start (at rest there), so the channel reads 4 mrad / 14 ms."""
    sensors = Aero2Sensors(PlantParameters(rate_window=0.01))
    sensors.measure((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    measured = sensors.measure((0.004, 0.002, 0.0, 0.0, 0.0, 0.0), 0.004)
    assert measured[2:] == pytest.approx((0.004 / 0.014, 0.002 / 0.014), rel=1e-12)


def test_a_start_in_motion_reads_its_rate_from_the_first_sample():
    """theta' = 0.5 rad/s at t = 0 (10 ms window, 2880 counts): the board counted before the
    run, so the first reading is 0.5 rad/s to one count per window (0.218 rad/s)."""
    sensors = Aero2Sensors(PlantParameters(counts_pitch=2880, counts_yaw=4096, rate_window=0.01))
    first = sensors.measure((0.1, 0.0, 0.5, -0.3, 0.0, 0.0), 0.0)
    assert abs(first[2] - 0.5) <= Q_PITCH / 0.01 and abs(first[3] + 0.3) <= Q_YAW / 0.01


@pytest.mark.parametrize("window", [-0.01, 1.5, math.inf, math.nan])
def test_bad_rate_window_is_refused(window):
    with pytest.raises(ValueError, match="rate_window"):
        PlantParameters(rate_window=window)


def _stepped_slave(values):
    slave = PlantSlave(instance_name="plant", resources=None)
    for name, value in values.items():
        setattr(slave, name, value)
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def test_plant_slave_reports_rate_channels_and_the_true_state(aero2_hifi):
    values = {**aero2_hifi.as_dict(), "theta_dot_0": 0.5, "psi_dot_0": -0.2}
    slave = _stepped_slave(values)
    # the board counted before the run: the first sample reads the initial rates
    assert abs(slave.theta_dot - 0.5) <= Q_PITCH / 0.01 and abs(slave.psi_dot + 0.2) <= Q_YAW / 0.01
    assert (slave.theta_dot_true, slave.psi_dot_true) == (0.5, -0.2)
    t = 0.0
    for _ in range(20):
        slave.do_step(t, 0.002)
        t += 0.002
    assert slave.theta == quantize(slave.theta_true, 2880)
    # the channel moves in whole counts per window
    counts_per_window = slave.theta_dot * 0.01 / Q_PITCH
    assert counts_per_window == pytest.approx(round(counts_per_window), abs=1e-6)
    assert abs(slave.theta_dot - slave.theta_dot_true) < Q_PITCH / 0.01 + 0.1


def test_plant_slave_state_restores_the_rate_history(aero2_hifi):
    slave = _stepped_slave({**aero2_hifi.as_dict(), "theta_dot_0": 0.5})
    t = 0.0
    for _ in range(10):
        slave.do_step(t, 0.002)
        t += 0.002
    saved = slave._get_fmu_state()
    outputs = []
    for run in range(2):
        if run:
            slave._set_fmu_state(saved)
        for k in range(10):
            slave.do_step(t + k * 0.002, 0.002)
        outputs.append((slave.theta, slave.theta_dot, slave.theta_true))
    assert outputs[0] == outputs[1]
