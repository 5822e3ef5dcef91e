"""The non-idealities of a real unit (fmu_src: stiction, pitch Coulomb friction, the thrust
dead zone and reverse gain, transport delays, the rest pitch, encoder zero offsets), each
against values computed by hand, off by default, and through the plant FMU."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_src.dynamics import Aero2Dynamics, thrust_voltage
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import PlantParameters
from fmu_src.plant import Aero2Plant, initial_state
from fmu_src.unit import Aero2Unit

H = 0.002
AERO2 = PlantParameters()
FS_YAW, FC_YAW = 0.0088, 0.0029  # N*m, the third-party identification's static and dynamic levels
BREAKAWAY_VY = FS_YAW / (AERO2.D_t * AERO2.Kyy)  # V: D_t Kyy Vy = Fs with Vp = 0, at rest
"""8.616 V: the rear-rotor voltage whose yaw torque just breaks the yaw axis free."""


def _run(unit: Aero2Unit, voltages, x0=(0.0, 0.0, 0.0, 0.0)):
    """States (k, 6) and readings (k, 4) of ``unit`` driven by voltages (k, 2) at 2 ms."""
    state = initial_state(*x0)
    states, readings = [], []
    for k, (vp, vy) in enumerate(voltages):
        readings.append(unit.measure(state, k * H))
        states.append(state)
        state = unit.step(state, k * H, H, vp, vy, 0.0, 0.0)
    return np.array(states), np.array(readings)


def test_yaw_stays_put_below_the_breakaway_torque_and_moves_above():
    unit_params = AERO2.with_values(Fs_yaw=FS_YAW, Fc_yaw=FC_YAW)
    assert BREAKAWAY_VY == pytest.approx(8.616, abs=1e-3)
    below, _ = _run(Aero2Unit(unit_params), [(0.0, 0.99 * BREAKAWAY_VY)] * 1000)
    assert np.all(below[:, 3] == 0.0) and np.all(below[:, 1] == 0.0)  # stuck, exactly
    assert np.ptp(below[:, 0]) > 1e-3  # while pitch moves under the rear rotor's Kpy
    above, _ = _run(Aero2Unit(unit_params), [(0.0, 1.01 * BREAKAWAY_VY)] * 500)
    assert above[-1, 3] > 0.01 and above[-1, 1] > 0.0
    # without stiction the same small voltage turns the beam at once
    free, _ = _run(Aero2Unit(AERO2.with_values(Fc_yaw=FC_YAW)), [(0.0, 0.99 * BREAKAWAY_VY)] * 10)
    assert free[-1, 3] > 0.0


def test_a_voltage_ramp_breaks_yaw_free_when_its_torque_reaches_fs():
    ramp = 10.0  # V/s
    voltages = [(0.0, ramp * k * H) for k in range(600)]
    states, _ = _run(Aero2Unit(AERO2.with_values(Fs_yaw=FS_YAW, Fc_yaw=FC_YAW)), voltages)
    moving = np.nonzero(states[:, 3] != 0.0)[0]
    assert len(moving)
    # the first sample in motion follows the step in which D_t Kyy Vy passed Fs (0.8616 s)
    assert moving[0] * H == pytest.approx(BREAKAWAY_VY / ramp, abs=2 * H)
    assert np.all(states[moving[0]:, 3] > 0.0)  # and it keeps turning under a rising torque


def test_a_turning_axis_sticks_when_it_slows_to_rest_and_stays():
    params = AERO2.with_values(Fs_yaw=FS_YAW, Fc_yaw=FC_YAW)
    states, _ = _run(Aero2Unit(params), [(0.0, 0.0)] * 1500, x0=(0.0, 0.0, 0.0, 0.3))
    stopped = np.nonzero(states[:, 3] == 0.0)[0]
    assert len(stopped) and np.all(states[stopped[0]:, 3] == 0.0)
    assert np.all(np.diff(states[stopped[0]:, 1]) == 0.0)
    # Coulomb friction alone leaves it creeping towards rest, never exactly at it
    creep, _ = _run(Aero2Unit(AERO2.with_values(Fc_yaw=FC_YAW)), [(0.0, 0.0)] * 1500,
                    x0=(0.0, 0.0, 0.0, 0.3))
    assert np.all(creep[:, 3] > 0.0)


def test_pitch_stiction_holds_the_beam_off_its_equilibrium():
    # at 0.05 rad the stiffness torque K_sp sin(0.05) = 3.7e-4 N*m is within Fs = 5e-4
    params = AERO2.with_values(Fs_pitch=5e-4, Fc_pitch=2e-4)
    states, _ = _run(Aero2Unit(params), [(0.0, 0.0)] * 200, x0=(0.05, 0.0, 0.0, 0.0))
    assert np.all(states[:, 0] == 0.05) and np.all(states[:, 2] == 0.0)
    # further out (0.1 rad: 7.4e-4 N*m) it swings back (lightly damped) and sticks at a
    # turning point where |K_sp sin(theta)| is within Fs
    states, _ = _run(Aero2Unit(params), [(0.0, 0.0)] * 5000, x0=(0.1, 0.0, 0.0, 0.0))
    assert states[-1, 2] == 0.0 and np.all(states[-100:, 0] == states[-1, 0])
    assert abs(AERO2.K_sp * math.sin(states[-1, 0])) <= 5e-4
    assert abs(states[-1, 0]) < 0.1


def test_pitch_coulomb_friction_by_hand():
    theta_dot, fc = 1.0, 3e-4
    plain = Aero2Dynamics(AERO2).accelerations(0.2, theta_dot, 0.0, 0.002, 0.0)[0]
    rubbed = Aero2Dynamics(AERO2.with_values(Fc_pitch=fc)).accelerations(0.2, theta_dot, 0.0,
                                                                         0.002, 0.0)[0]
    assert plain - rubbed == pytest.approx(fc * math.tanh(theta_dot / 0.01) / AERO2.Jp, rel=1e-12)


def test_the_thrust_dead_zone_and_reverse_gain_by_hand():
    assert thrust_voltage(0.3, 0.5, 0.7) == 0.0
    assert thrust_voltage(-0.5, 0.5, 0.7) == 0.0
    assert thrust_voltage(2.0, 0.5, 0.7) == 1.5
    assert thrust_voltage(-2.0, 0.5, 0.7) == pytest.approx(-1.05)
    d = Aero2Dynamics(AERO2.with_values(deadzone_p=0.5, reverse_thrust_p=0.7, deadzone_y=0.2))
    b = AERO2.D_t
    tau_p, tau_y = d.torques(-2.0, 3.0)
    assert tau_p == pytest.approx(b * (AERO2.Kpp * -1.05 + AERO2.Kpy * 2.8), rel=1e-12)
    assert tau_y == pytest.approx(b * (AERO2.Kyp * -1.05 + AERO2.Kyy * 2.8), rel=1e-12)
    # in the plant: a front rotor within its dead zone leaves the beam at rest
    plant = Aero2Plant(AERO2.with_values(deadzone_p=1.0))
    assert plant.step(initial_state(), 0.9, 0.0, 0.0, 0.0, 0.1)[:4] == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("samples", [1, 5])
def test_a_command_delay_of_n_samples_shifts_the_motion_by_n_samples(samples):
    rng = np.random.default_rng(samples)
    voltages = rng.uniform(-10, 10, (400, 2))
    lagged = AERO2.with_values(tau_rotor=0.165, delay_command=samples * H)
    delayed, _ = _run(Aero2Unit(lagged), voltages)
    shifted = np.vstack([np.zeros((samples, 2)), voltages[:-samples]])
    reference, _ = _run(Aero2Unit(lagged.with_values(delay_command=0.0)), shifted)
    assert np.array_equal(delayed, reference)


def test_a_delay_between_samples_switches_the_command_within_the_step():
    # 1.5 samples: over [t_k, t_k + h] the rotors get V_k-2 for h/2, then V_k-1
    voltages = np.random.default_rng(3).uniform(-10, 10, (300, 2))
    params = AERO2.with_values(tau_rotor=0.165)
    delayed, _ = _run(Aero2Unit(params.with_values(delay_command=1.5 * H)), voltages)
    halves = np.repeat(voltages, 2, axis=0)
    halves = np.vstack([np.zeros((3, 2)), halves[:-3]])
    unit, state, fine = Aero2Unit(params), initial_state(), []
    for k, (vp, vy) in enumerate(halves):
        if k % 2 == 0:
            fine.append(state)
        state = unit.step(state, k * H / 2, H / 2, vp, vy, 0.0, 0.0)
    assert np.max(np.abs(delayed - np.array(fine))) < 1e-12


def test_a_measurement_delay_shifts_the_readings_not_the_state():
    voltages = np.random.default_rng(5).uniform(-8, 8, (300, 2))
    counted = AERO2.with_values(counts_pitch=2880, counts_yaw=4096, rate_window=0.01)
    states, readings = _run(Aero2Unit(counted.with_values(delay_measurement=4 * H)), voltages)
    plain_states, plain = _run(Aero2Unit(counted), voltages)
    assert np.array_equal(states, plain_states)
    assert np.array_equal(readings[4:, :2], plain[:-4, :2])
    # before the run the unit was at rest: the first readings are of that rest
    assert np.all(readings[:4, :2] == 0.0)


def test_the_rest_pitch_and_the_encoder_offsets():
    params = AERO2.with_values(theta_rest=-0.04, theta_enc_offset=0.01, psi_enc_offset=-0.02,
                               counts_pitch=2880, counts_yaw=4096)
    resting, _ = _run(Aero2Unit(params), [(0.0, 0.0)] * 500, x0=(-0.04, 0.0, 0.0, 0.0))
    assert np.all(resting[:, 0] == -0.04)  # no thrust, no torque at the rest pitch
    pull = Aero2Dynamics(params).accelerations(0.0, 0.0, 0.0, 0.0, 0.0)[0]
    assert pull == pytest.approx(-AERO2.K_sp * math.sin(0.04) / AERO2.Jp, rel=1e-12)
    states, readings = _run(Aero2Unit(params), [(0.0, 0.0)] * 2)
    count_p, count_y = 2 * math.pi / 2880, 2 * math.pi / 4096
    assert readings[0, 0] == pytest.approx(round(0.01 / count_p) * count_p, abs=1e-15)
    assert readings[0, 1] == pytest.approx(round(-0.02 / count_y) * count_y, abs=1e-15)
    level = params.with_values(Jy_pitch=0.0)  # equilibrium_pitch leaves the centrifugal term out
    assert Aero2Plant(level).equilibrium_pitch(0.0, 0.0) == pytest.approx(-0.04, rel=1e-12)


def test_every_new_effect_is_off_by_default_and_refused_when_wrong():
    p = PlantParameters()
    assert (p.Fc_pitch, p.Fs_pitch, p.Fs_yaw, p.deadzone_p, p.deadzone_y) == (0.0,) * 5
    assert (p.reverse_thrust_p, p.reverse_thrust_y) == (1.0, 1.0)
    assert (p.delay_command, p.delay_measurement, p.theta_rest) == (0.0, 0.0, 0.0)
    assert (p.theta_enc_offset, p.psi_enc_offset) == (0.0, 0.0)
    for values, words in (({"Fs_yaw": 0.001, "Fc_yaw": 0.0029}, "Fs_yaw"),
                          ({"deadzone_p": -0.1}, "deadzone_p"),
                          ({"delay_command": 2.0}, "delay_command"),
                          ({"delay_measurement": math.nan}, "delay_measurement"),
                          ({"theta_rest": 1.0}, "theta_rest"),
                          ({"reverse_thrust_y": -1.0}, "reverse_thrust_y")):
        with pytest.raises(ParameterError, match=words):
            p.with_values(**values)


def test_the_plant_fmu_runs_the_non_idealities_as_fmu_src_does(plant_fmu):
    """Through FMI: a plant FMU with stiction, a dead zone and both delays reads what the
    unit of fmu_src reads, step for step, and its saved state carries the delays' history."""
    from fmu_helpers import FMUInstance

    params = AERO2.with_values(tau_rotor=0.165, Fs_yaw=FS_YAW, Fc_yaw=FC_YAW, Fs_pitch=3e-4,
                               Fc_pitch=1e-4, deadzone_p=0.3, reverse_thrust_y=0.6,
                               delay_command=0.007, delay_measurement=0.004,
                               counts_pitch=2880, counts_yaw=4096, rate_window=0.01)
    voltages = np.random.default_rng(9).uniform(-12, 12, (400, 2))
    _, expected = _run(Aero2Unit(params), voltages)
    inst = FMUInstance(plant_fmu, "nonideal_plant")
    inst.set_parameters(params)
    inst.initialize()
    names = ("theta", "psi", "theta_dot", "psi_dot")
    got = []
    for k, (vp, vy) in enumerate(voltages):
        got.append(inst.get(*names))
        if k == 200:
            saved = inst.slave.getFMUstate()
        inst.set(Vp=vp, Vy=vy)
        inst.slave.doStep(k * H, H)
    assert np.array_equal(np.array(got), expected)
    inst.slave.setFMUstate(saved)
    again = []
    for k in range(200, 400):
        again.append(inst.get(*names))
        inst.set(Vp=voltages[k, 0], Vy=voltages[k, 1])
        inst.slave.doStep(k * H, H)
    assert np.array_equal(np.array(again), expected[200:])
    assert inst.errors() == []
    inst.free()
