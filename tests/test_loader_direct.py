"""The native loader's direct set_real and get_real (cosim/fmus/loader.c, "the step loop's
calls"): through FMI, as FMPy calls it, the loader calls the project's slaves itself, and
the values, statuses and messages are what pythonfmu's path gives."""
from __future__ import annotations

import ctypes
import gc
import math


from fmu_helpers import FMUInstance
from test_status_codes import status


def calls_slave(inst: FMUInstance) -> bool:
    query = inst.slave.dll.aero2_loader_calls_slave
    query.argtypes, query.restype = [ctypes.c_void_p], ctypes.c_int
    return bool(query(inst.slave.component))



def python_slave(instance_name: str):
    """The Aero2Plant slave object that the FMU's instance ``instance_name`` runs (in this
    process: FMPy's host is Python)."""
    return next(o for o in gc.get_objects() if type(o).__name__ == "Aero2Plant"
                and vars(o).get("instance_name") == instance_name)


def test_the_loader_calls_the_slave_directly_and_again_after_reset(plant_fmu):
    inst = FMUInstance(plant_fmu, "direct")
    assert calls_slave(inst)
    inst.initialize(theta_0=0.25)
    assert inst.get("theta_true", "psi_true") == [0.25, 0.0]
    inst.slave.reset()
    assert calls_slave(inst)  # the slave reset constructed, not the freed one
    inst.initialize(theta_0=-0.125)
    assert inst.get("theta_true") == [-0.125]
    inst.free()


def test_direct_values_follow_every_step_and_every_list(plant_fmu):
    """The value-reference lists are kept between calls: a changed list, or the same list
    with new values, gives the values the slave holds."""
    inst = FMUInstance(plant_fmu, "lists")
    inst.initialize()
    outputs = ("theta_true", "psi_true", "theta_dot_true", "psi_dot_true")
    seen = []
    for k in range(5):
        inst.set(Vp=12.0, Vy=-6.0 * k)
        inst.slave.doStep(k * 0.002, 0.002)
        seen.append(inst.get(*outputs))
        assert inst.get("psi_dot_true", "theta_true") == [seen[-1][3], seen[-1][0]]
    assert len({tuple(v) for v in seen}) == 5
    assert inst.get("Vy") == [-24.0]  # the input as last set
    inst.free()


def test_direct_set_refuses_a_nan_with_the_slaves_message(plant_fmu):
    inst = FMUInstance(plant_fmu, "nan_direct")
    inst.initialize()
    inst.set(Vp=1.0)
    assert status(lambda: inst.slave.setReal([plant_fmu.vr("Vp")], [math.nan])) == "error"
    assert any("Vp = nan rejected" in m for m in inst.errors()), inst.messages
    assert inst.get("Vp") == [1.0]
    inst.free()


def test_direct_get_of_an_unknown_reference_is_an_error_naming_it(plant_fmu):
    inst = FMUInstance(plant_fmu, "unknown_vr")
    inst.initialize()
    assert status(lambda: inst.slave.getReal([plant_fmu.vr("theta"), 100000])) == "error"
    assert any("unknown value reference 100000" in m for m in inst.errors()), inst.messages
    inst.free()


def test_an_exception_in_the_slave_ends_the_instance_as_through_pythonfmu(plant_fmu):
    """GuardedSlave raises nothing into the host; if a slave did, the direct call returns
    fmi2Fatal with the exception in its message, as pythonfmu's wrapper did, later calls are
    refused without crashing the host, and the instance can be freed."""
    inst = FMUInstance(plant_fmu, "raising_slave")
    inst.initialize()
    inst.get("theta", "psi")
    inst.get("theta", "psi")  # the fetch of this list is cached now
    slave = python_slave("raising_slave")

    def broken(_attributes):
        raise RuntimeError("broken fetch")

    slave._fetch_reals = broken
    assert status(lambda: inst.get("theta", "psi")) == "fatal"
    assert any("fmi2GetReal: the slave's get_real raised RuntimeError('broken fetch')" in m
               for _status, _category, m in inst.messages), inst.messages
    assert status(lambda: inst.slave.doStep(0.0, 0.002)) == "error"
    assert any("fmi2DoStep refused: the instance returned fmi2Fatal before" in m
               for _status, _category, m in inst.messages), inst.messages
    inst.free()


def test_a_failed_pass_of_the_messages_ends_the_instance(plant_fmu):
    """The slave's messages reach the host through pythonfmu (an fmi2SetInteger of no
    values); if that call fails, pythonfmu has released its instance: the call returns
    fmi2Fatal and the instance takes no more calls, so nothing is released twice."""
    inst = FMUInstance(plant_fmu, "failed_flush")
    inst.initialize()
    slave = python_slave("failed_flush")

    def broken(_vrs, _values):
        raise RuntimeError("broken set_integer")

    slave.set_integer = broken
    assert status(lambda: inst.slave.setReal([plant_fmu.vr("Vp")], [math.nan])) == "fatal"
    assert status(lambda: inst.get("theta")) == "error"  # refused by the loader
    inst.free()
