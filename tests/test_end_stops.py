"""The pitch end-stops (``theta_stop``, default pi/2): the plant meets them without rebound,
leaves them as a free beam would from rest there, and a scenario whose pitch reference
reaches them is refused before anything runs."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.scenarios.scenario import SCENARIO_DIR
from fmu_src.dynamics import Aero2Dynamics
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import PlantParameters
from fmu_src.plant import Aero2Plant, initial_state

from test_input_checks import _copy, _refused
from test_slaves_inprocess import errors, vrs

H = 0.002
STOP = 0.3  # rad: a stop a lab might measure, inside the default's pi/2


def _drive(plant: Aero2Plant, state, Vp: float, seconds: float) -> np.ndarray:
    rows = [state]
    for _ in range(int(round(seconds / H))):
        state = plant.step(state, Vp, 0.0, 0.0, 0.0, H)
        rows.append(state)
    return np.asarray(rows)


def test_a_beam_driven_into_its_stop_rests_there():
    """24 V on the front rotor lifts the beam from 0.2 rad onto a 0.3 rad stop: it reaches
    the stop when the free motion does (solve_ivp with an event, 1e-12 tolerances), never
    passes it, and rests there with no rate while the torque presses it on."""
    params = PlantParameters(theta_stop=STOP)
    plant = Aero2Plant(params)
    rows = _drive(plant, initial_state(0.2), 24.0, 1.0)
    theta, theta_dot = rows[:, 0], rows[:, 2]
    assert theta.max() == STOP and np.all(theta <= STOP)
    landed = int(np.argmax(theta == STOP))
    assert np.all(theta[landed:] == STOP) and np.all(theta_dot[landed:] == 0.0)

    dynamics = Aero2Dynamics(params)
    u = plant.rotor_inputs(24.0, 0.0, 0.0, 0.0)

    def reaches_stop(_t, x):
        return x[0] - STOP
    reaches_stop.terminal = True
    free = solve_ivp(lambda _t, x: dynamics.rates(*x, *u), (0.0, 1.0), initial_state(0.2),
                     events=reaches_stop, rtol=1e-12, atol=1e-12, method="DOP853")
    (contact,) = free.t_events[0]
    # The plant resolves a contact at the end of the substep (2 ms) that crosses the stop.
    assert (landed - 1) * H < contact <= landed * H


def test_a_beam_leaves_its_stop_as_a_free_beam_from_rest_there():
    """With the thrust off, the stiffness pulls the beam back: after the contact the motion
    is that of a free plant started at the stop at rest (the contact leaves nothing else
    behind), to the bit."""
    plant = Aero2Plant(PlantParameters(theta_stop=STOP))
    pressed = _drive(plant, initial_state(0.2), 24.0, 1.0)[-1]
    assert pressed[0] == STOP and pressed[2] == 0.0
    released = _drive(plant, tuple(pressed), 0.0, 1.0)
    free = _drive(Aero2Plant(PlantParameters()), (STOP, *pressed[1:]), 0.0, 1.0)
    assert released[-1, 0] < STOP - 0.05  # it left
    np.testing.assert_array_equal(released, free)


def test_the_stops_hold_both_ways_and_are_checked():
    """The lower stop holds as the upper one does; a stop at 0 or beyond a half turn (but
    inf: none) is not a plant parameter."""
    plant = Aero2Plant(PlantParameters(theta_stop=STOP))
    rows = _drive(plant, initial_state(-0.2), -24.0, 1.0)
    assert rows[:, 0].min() == -STOP and rows[-1, 2] == 0.0
    for bad in (0.0, math.pi + 1e-9, math.nan):
        with pytest.raises(ParameterError, match="theta_stop"):
            PlantParameters(theta_stop=bad)


def test_the_plant_fmu_refuses_a_start_beyond_its_stops():
    """theta_0 beyond theta_stop is an initialisation error of the plant slave, naming both."""
    from plant_fmu.aero2plant_slave import Aero2Plant as PlantSlave

    slave = PlantSlave(instance_name="p")
    vr = vrs(slave)
    slave.set_real([vr["theta_stop"], vr["theta_0"]], [STOP, 0.4])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert any("theta_0 = 0.4" in m and "theta_stop = 0.3" in m for m in errors(slave)), \
        errors(slave)


def test_a_reference_beyond_the_stops_is_refused(tmp_path, capsys):
    """A pitch reference reaching the stops (a 5 rad offset used to drive the simulated beam
    to -3.1 rad, through the table) is one line naming the field, the peak and the stop,
    exit 2, and no folder; a stop of the scenario's own counts, and a reference within it
    runs."""
    big = _copy(tmp_path, "undisturbed", "offset = 0.25 ", "offset = 5.0 ")
    out = tmp_path / "out"
    _refused(capsys, ["run", "--scenario", str(big), "--out", str(out), "--no-plots"],
             "reference.theta", "5.15 rad", "+-1.571 rad", "theta_stop")
    assert not out.exists()
    narrow = _copy(tmp_path, "undisturbed", "[plant]", "[plant]\ntheta_stop = 0.35")
    _refused(capsys, ["run", "--scenario", str(narrow), "--out", str(out), "--no-plots"],
             "reference.theta", "0.4 rad", "+-0.35 rad")
    assert (SCENARIO_DIR / "undisturbed.toml").read_text().count("offset = 0.25 ") == 1


def test_the_controllers_internal_reference_is_held_to_the_stops_too(tmp_path, capsys):
    """With internal_reference on, the controller tracks its own sinusoid: one beyond the
    stops is refused as a scenario reference is (it ran, and drove the beam up to 1.06 rad
    in 2 s at 24 V)."""
    internal = _copy(tmp_path, "undisturbed", "\n[controller]",
                     "\n[controller]\ninternal_reference = true\ntheta_ref_offset = 5.0\n#")
    _refused(capsys, ["run", "--scenario", str(internal), "--out", str(tmp_path / "o"),
                      "--no-plots"], "internal_reference", "5 rad", "+-1.571 rad")
