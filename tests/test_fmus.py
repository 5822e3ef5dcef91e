"""The built FMUs through FMPy (PythonFMU's "level 2" tests).

Both FMUs are built once per session by :func:`cosim.fmus.build.build_all` (fixture in
conftest.py) and driven by the small Gauss-Seidel master of :mod:`fmu_helpers`.
"""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmu_slave.plant_interface import TRUE_STATE
from fmu_src.control import IPBSMCGains
from fmu_src.noise import BandLimitedWhiteNoise
from fmu_src.reference import Sinusoid
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop

from fmu_helpers import (CONTROLLER_OUTPUTS, PLANT_OUTPUTS, FMUInstance, free_loop, make_loop,
                         max_abs_diff, status_of)

H = 0.002
REF_THETA = Sinusoid(amplitude=0.3, frequency=0.05)
REF_PSI = Sinusoid(amplitude=1.0, frequency=0.05)
COMPARED = (*PLANT_OUTPUTS, *CONTROLLER_OUTPUTS)


# --- model descriptions -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["Aero2Plant", "IPBSMC"])
def test_validate_fmu(built_fmus, name):
    """``fmpy.validation.validate_fmu`` finds no problem in either FMU."""
    assert validate_fmu(str(built_fmus[name].path)) == []


@pytest.mark.parametrize("name", ["Aero2Plant", "IPBSMC"])
def test_model_description_documents_every_variable(built_fmus, name):
    """Every variable has a description, every Real a unit defined in UnitDefinitions, and
    the FMU declares what the project relies on (no external tool, FMU state handling)."""
    md = built_fmus[name].model_description
    defined = {u.name for u in md.unitDefinitions}
    assert md.modelVariables
    for var in md.modelVariables:
        assert var.description, var.name
        if var.type == "Real":
            assert var.unit, var.name
            assert var.unit in defined, (var.name, var.unit)
    cs = md.coSimulation
    assert cs.modelIdentifier == name
    assert not cs.needsExecutionTool
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert md.initialUnknowns, "InitialUnknowns missing"


def test_plant_outputs_have_no_direct_feedthrough(plant_fmu, controller_fmu):
    """Plant outputs declare empty dependencies (the angles do not depend on the voltages
    at the same instant), so importers see no algebraic loop; the sampled controller's
    outputs change only in doStep and declare none either."""
    md = plant_fmu.model_description
    assert [u.variable.name for u in md.outputs] == [*PLANT_OUTPUTS, *(n for n, _, _ in TRUE_STATE)]
    for unknown in md.outputs:
        assert unknown.dependencies == [], unknown.variable.name
    for unknown in controller_fmu.model_description.outputs:
        assert unknown.dependencies == [], unknown.variable.name


def test_every_fmu_declares_its_default_experiment(built_fmus):
    """Start 0, stop 30 s, step 2 ms in every model description: what a tool runs when it
    is told nothing (the controllers' behaviour depends on the step)."""
    from fmpy import read_model_description

    for name, fmu in built_fmus.items():
        experiment = read_model_description(str(fmu.path)).defaultExperiment
        assert experiment is not None, name
        assert (float(experiment.startTime), float(experiment.stopTime),
                float(experiment.stepSize)) == (0.0, 30.0, 0.002), name


def test_bundled_libraries_are_renamed(built_fmus):
    """Each FMU carries its own renamed copy of the model library (two FMUs in one process
    must not import each other's modules)."""
    for name, prefix in (("Aero2Plant", "aero2plant"), ("IPBSMC", "ipbsmc")):
        names = zipfile.ZipFile(built_fmus[name].path).namelist()
        assert f"resources/{prefix}_fmu_src/plant.py" in names
        assert f"resources/{prefix}_fmu_slave/guarded.py" in names
        assert not any(n.startswith(("resources/fmu_src/", "resources/fmu_slave/")) for n in names)


def test_plant_outputs_defined_in_initialization_mode(plant_fmu):
    """In initialisation mode the plant's outputs are its initial state (the InitialUnknowns
    theta(theta_0, counts_pitch), ...), not the variables' start values: libcosim reads
    them there to initialise the controller."""
    inst = FMUInstance(plant_fmu, "init_plant")
    inst.set(theta_0=0.1, psi_0=-0.2, psi_dot_0=0.3, counts_yaw=4096)
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    res = 2 * math.pi / 4096
    assert inst.get(*PLANT_OUTPUTS) == [0.1, round(-0.2 / res) * res, 0.0, 0.3]
    inst.set(theta_0=0.15)  # parameters may still change in initialisation mode
    assert inst.get("theta") == [0.15]
    inst.slave.exitInitializationMode()
    assert inst.get("theta") == [0.15]
    inst.free()


# --- closed loop against the direct simulation --------------------------------------------

def _direct(params, steps, h=H, gains=None, x0=(0.0, 0.0, 0.0, 0.0), disturbance=None,
            ref_theta=REF_THETA, ref_psi=REF_PSI):
    return simulate_closed_loop(ClosedLoopCase(
        plant=params, gains=gains or IPBSMCGains(), reference_theta=ref_theta,
        reference_psi=ref_psi, duration=steps * h, step=h, x0=x0, disturbance=disturbance))


def _assert_same(fmu_run, direct, atol=1e-12):
    assert len(fmu_run["time"]) == len(direct["time"])
    assert np.array_equal(fmu_run["time"], direct["time"])
    for name in COMPARED:
        diff = max_abs_diff(fmu_run[name], direct[name])
        assert diff <= atol, f"{name}: {diff:.3g}"


CASES = {
    "aero2": dict(set="aero2", x0=(0.1, -0.2, 0.0, 0.0), noise=None),
    "aero2_disturbed": dict(set="aero2", x0=(0.0, 0.0, 0.0, 0.0), noise=(1.0, 1.0)),
    "aero2_hifi": dict(set="aero2_hifi", x0=(0.05, 0.1, 0.0, 0.0), noise=(0.5, 0.5)),
    "paper": dict(set="paper", x0=(0.1, 0.2, 0.0, 0.0), noise=None),
}


@pytest.mark.parametrize("internal_reference", [False, True], ids=["ref_inputs", "internal_ref"])
@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_matches_direct_simulation(request, plant_fmu, controller_fmu, case,
                                               internal_reference):
    """Plant and controller FMUs in Gauss-Seidel (controller first) reproduce
    simulate_closed_loop to round-off (atol 1e-12) over 3 s at 2 ms: measurements,
    voltages, sliding variables and errors; with the references fed through the inputs or
    generated inside the controller; with and without the matched disturbance."""
    spec = CASES[case]
    params = request.getfixturevalue(spec["set"])
    steps = 1500
    dist = None
    if spec["noise"]:
        noise = BandLimitedWhiteNoise(spec["noise"], sample_time=0.01, seed=11, duration=steps * H)
        dist = noise.at_times(np.arange(steps) * H)
    loop = make_loop(plant_fmu, controller_fmu, params, H, x0=spec["x0"],
                     reference_theta=REF_THETA, reference_psi=REF_PSI,
                     internal_reference=internal_reference, disturbance=dist)
    try:
        run = loop.run(steps)
    finally:
        free_loop(loop)
    direct = _direct(params, steps, x0=spec["x0"], disturbance=dist)
    _assert_same(run, direct)
    assert np.abs(run["Vp"]).max() > 0.5  # a loop that does something
    assert loop.plant.errors() == [] and loop.controller.errors() == []


def test_two_loops_interleaved(plant_fmu, controller_fmu, aero2, paper):
    """Two instances of each FMU in one process: two closed loops with different parameters,
    gains, references and initial states, stepped alternately, give exactly what each
    gives alone (no state shared between instances or between the two FMUs)."""
    steps = 500
    spec_a = dict(params=aero2, h=H, reference_theta=REF_THETA, reference_psi=REF_PSI,
                  x0=(0.1, 0.0, 0.0, 0.0))
    spec_b = dict(params=paper, h=H, gains=IPBSMCGains(lambda_theta=5.0, gamma_psi=0.02),
                  reference_theta=Sinusoid(0.2, 0.3), reference_psi=Sinusoid(-0.5, 0.1, phase=1.0),
                  internal_reference=True, x0=(-0.1, 0.3, 0.0, 0.0))
    alone = []
    for i, spec in enumerate((spec_a, spec_b)):
        loop = make_loop(plant_fmu, controller_fmu, name=f"_alone{i}", **spec)
        alone.append(loop.run(steps))
        free_loop(loop)
    loops = [make_loop(plant_fmu, controller_fmu, name=f"_together{i}", **spec)
             for i, spec in enumerate((spec_a, spec_b))]
    for _ in range(steps):
        for loop in loops:
            loop.step()
    together = [loop.result() for loop in loops]
    for loop in loops:
        free_loop(loop)
    for a, t in zip(alone, together):
        for name in COMPARED:
            assert np.array_equal(a[name], t[name]), name
    assert max_abs_diff(alone[0]["theta"], alone[1]["theta"]) > 0.01  # really different loops
    # And both equal the direct simulation of their case.
    _assert_same(alone[0], _direct(aero2, steps, x0=spec_a["x0"]))
    _assert_same(alone[1], _direct(paper, steps, gains=spec_b["gains"], x0=spec_b["x0"],
                                   ref_theta=spec_b["reference_theta"],
                                   ref_psi=spec_b["reference_psi"]))


# --- FMU state ----------------------------------------------------------------------------

def _state_columns(run):
    return {name: run[name] for name in (*COMPARED, "e_int_theta", "e_int_psi")}


def test_fmu_state_get_set_and_serialize(plant_fmu, controller_fmu, aero2_hifi):
    """Save both FMUs' state after N steps, run M more, restore (getFMUstate/setFMUstate),
    run M again: identical outputs, integral of the error included. The same through
    serialize/deserialize, and into fresh instances of the same FMUs. aero2_hifi, so that
    the rotor lag state matters too."""
    n, m = 300, 200
    loop = make_loop(plant_fmu, controller_fmu, aero2_hifi, H, reference_theta=REF_THETA,
                     reference_psi=REF_PSI, name="_state")
    loop.run(n)
    p_state = loop.plant.slave.getFMUstate()
    c_state = loop.controller.slave.getFMUstate()
    p_bytes = loop.plant.slave.serializeFMUstate(p_state)
    c_bytes = loop.controller.slave.serializeFMUstate(c_state)
    first = _state_columns(loop.run(m))
    assert np.abs(first["e_int_theta"]).max() > 0  # the integral is part of what is compared

    loop.plant.slave.setFMUstate(p_state)
    loop.controller.slave.setFMUstate(c_state)
    loop.k = n
    again = _state_columns(loop.run(m))
    for name in first:
        assert np.array_equal(first[name], again[name]), name

    loop.plant.slave.setFMUstate(loop.plant.slave.deSerializeFMUstate(p_bytes))
    loop.controller.slave.setFMUstate(loop.controller.slave.deSerializeFMUstate(c_bytes))
    loop.k = n
    third = _state_columns(loop.run(m))
    for name in first:
        assert np.array_equal(first[name], third[name]), name
    loop.plant.slave.freeFMUstate(p_state)
    loop.controller.slave.freeFMUstate(c_state)
    assert loop.plant.errors() == [] and loop.controller.errors() == []

    # Deserialized into fresh instances (which start at t = 0 with the FMU defaults).
    fresh = make_loop(plant_fmu, controller_fmu, aero2_hifi, H, reference_theta=REF_THETA,
                      reference_psi=REF_PSI, name="_fresh")
    _restore_serialized(fresh, p_bytes, c_bytes, n)
    fourth = _state_columns(fresh.run(m))
    for name in first:
        assert np.array_equal(first[name], fourth[name]), name
    free_loop(loop)
    free_loop(fresh)


def _restore_serialized(loop, plant_bytes: bytes, controller_bytes: bytes, k: int) -> None:
    """Deserialize saved states into ``loop``'s instances and continue from step ``k``."""
    for fmu, data in ((loop.plant, plant_bytes), (loop.controller, controller_bytes)):
        fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(data))
    loop.k = k


def test_serialized_state_carries_the_parameters(plant_fmu, controller_fmu, paper, aero2):
    """A state serialized from a paper-set loop and deserialized into instances set up with
    the aero2 set continues the paper-set run: parameters are part of the FMU state, and the
    model is rebuilt from them on restore."""
    n, m = 100, 100
    loop = make_loop(plant_fmu, controller_fmu, paper, H, reference_theta=REF_THETA,
                     reference_psi=REF_PSI, name="_paper")
    loop.run(n)
    p_bytes = loop.plant.slave.serializeFMUstate(loop.plant.slave.getFMUstate())
    c_bytes = loop.controller.slave.serializeFMUstate(loop.controller.slave.getFMUstate())
    expected = _state_columns(loop.run(m))
    other = make_loop(plant_fmu, controller_fmu, aero2, H, reference_theta=REF_THETA,
                      reference_psi=REF_PSI, name="_aero2")
    _restore_serialized(other, p_bytes, c_bytes, n)
    got = _state_columns(other.run(m))
    for name in expected:
        assert np.array_equal(expected[name], got[name]), name
    free_loop(loop)
    free_loop(other)


# --- bad input through FMI ----------------------------------------------------------------

def _expect_refused_step(inst, t, h):
    """doStep must fail with discard or error, not fatal (FMPy raises FMICallException)."""
    with pytest.raises(FMICallException) as info:
        inst.do_step(t, h)
    assert status_of(info.value) in ("discard", "error"), status_of(info.value)
    return info.value


def _expect_error(call):
    """The call itself returns fmi2Error (FMPy raises FMICallException): the call that
    rejects a value or fails says so, not a later one."""
    with pytest.raises(FMICallException) as info:
        call()
    assert status_of(info.value) == "error", status_of(info.value)


def _still_alive(plant_fmu, controller_fmu, aero2):
    """A fresh closed loop still runs correctly in this process."""
    loop = make_loop(plant_fmu, controller_fmu, aero2, H, reference_theta=REF_THETA,
                     reference_psi=REF_PSI, name="_alive")
    run = loop.run(20)
    free_loop(loop)
    _assert_same(run, _direct(aero2, 20))


def _initialized(fmu, name, **values):
    inst = FMUInstance(fmu, name)
    inst.initialize(**values)
    return inst


def test_fmi_nan_input(plant_fmu, controller_fmu, aero2):
    """NaN on the plant's Vp input: fmi2SetReal returns fmi2Error, the next doStep is refused
    too, and the logger callback got a message naming Vp and the value."""
    inst = _initialized(plant_fmu, "nan_plant")
    _expect_error(lambda: inst.set(Vp=math.nan))
    _expect_refused_step(inst, 0.0, H)
    assert any("Vp" in m and "nan" in m for m in inst.errors()), inst.messages
    assert inst.get("theta") == [0.0]  # the instance still answers
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_zero_inertia(plant_fmu, controller_fmu, aero2):
    """Jp = 0 is rejected by fmi2SetReal (fmi2Error) with a message naming Jp; the
    initialisation that follows is an error too (tests/test_host_rules.py), and the plant
    refuses to step."""
    inst = FMUInstance(plant_fmu, "jp_plant")
    _expect_error(lambda: inst.set(Jp=0.0))
    _expect_error(inst.initialize)
    _expect_refused_step(inst, 0.0, H)
    assert any("Jp" in m and "> 0" in m for m in inst.errors()), inst.messages
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_singular_lambda(plant_fmu, controller_fmu, aero2):
    """A singular Lambda (Kpp*Kyy == Kpy*Kyp) in the controller's model: a message says so
    and fmi2ExitInitializationMode, where it is found, returns fmi2Error; doStep is refused."""
    inst = FMUInstance(controller_fmu, "singular_ctrl")
    inst.set(Kpp=0.002, Kyy=0.003, Kpy=0.001, Kyp=0.006)
    _expect_error(inst.initialize)
    _expect_refused_step(inst, 0.0, H)
    assert any("singular" in m for m in inst.errors()), inst.messages
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_unknown_value_reference(plant_fmu, controller_fmu, aero2):
    """An unknown value reference in fmi2SetReal/fmi2GetReal is reported by number."""
    inst = _initialized(controller_fmu, "vr_ctrl")
    _expect_error(lambda: inst.slave.getReal([999]))
    assert any("unknown value reference 999" in m for m in inst.errors()), inst.messages
    _expect_error(lambda: inst.slave.setReal([999], [1.0]))
    assert sum("unknown value reference 999" in m for m in inst.errors()) == 2
    _expect_refused_step(inst, 0.0, H)
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_negative_step_size(plant_fmu, controller_fmu, aero2):
    """doStep with a negative step size returns discard/error with a message giving it."""
    inst = _initialized(plant_fmu, "neg_plant")
    _expect_refused_step(inst, 0.0, -H)
    assert any("step size" in m and "-0.002" in m for m in inst.errors()), inst.messages
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_setting_an_output(plant_fmu, controller_fmu, aero2):
    """fmi2SetReal on an output is refused with a message; the output keeps its value."""
    inst = _initialized(plant_fmu, "out_plant", theta_0=0.25)
    _expect_error(lambda: inst.set(theta=1.0))
    assert inst.get("theta") == [0.25]
    assert any("theta is an output" in m for m in inst.errors()), inst.messages
    inst.free()
    _still_alive(plant_fmu, controller_fmu, aero2)


def test_fmi_reset_clears_a_fault(plant_fmu):
    """After a refused step, fmi2Reset and a new initialisation give a working plant."""
    inst = _initialized(plant_fmu, "reset_plant")
    _expect_error(lambda: inst.set(Vp=math.inf))
    _expect_refused_step(inst, 0.0, H)
    inst.slave.reset()
    inst.initialize(theta_0=0.1)
    inst.set(Vp=2.0)
    inst.do_step(0.0, H)
    assert inst.get("theta")[0] != 0.1
    inst.free()
