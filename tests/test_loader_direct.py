"""The native loader's direct set_real and get_real (cosim/fmus/loader.c, "the step loop's
calls"): through FMI, as FMPy calls it, the loader calls the project's slaves itself, and
the values, statuses and messages are what pythonfmu's path gives."""
from __future__ import annotations

import ctypes
import math


from fmu_helpers import FMUInstance
from test_status_codes import status


def calls_slave(inst: FMUInstance) -> bool:
    query = inst.slave.dll.aero2_loader_calls_slave
    query.argtypes, query.restype = [ctypes.c_void_p], ctypes.c_int
    return bool(query(inst.slave.component))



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


def test_an_exception_in_the_slave_is_an_error_of_the_call_not_a_crash(plant_fmu):
    """GuardedSlave raises nothing into the host; if a slave did, the direct call returns
    fmi2Error with a message naming the method, and the instance stays usable (through
    pythonfmu the exception ended the instance with fmi2Fatal)."""
    import gc

    inst = FMUInstance(plant_fmu, "raising_slave")
    inst.initialize()
    inst.get("theta", "psi")
    inst.get("theta", "psi")  # the fetch of this list is cached now
    slave = next(o for o in gc.get_objects() if getattr(o, "instance_name", None) == "raising_slave"
                 and hasattr(o, "_fetch_reals"))
    fetch = slave._fetch_reals

    def broken(_attributes):
        raise RuntimeError("broken fetch")

    slave._fetch_reals = broken
    assert status(lambda: inst.get("theta", "psi")) == "error"
    assert any("fmi2GetReal: the slave's get_real raised an exception" in m
               for m in inst.errors()), inst.messages
    slave._fetch_reals = fetch
    assert inst.get("theta", "psi") == [0.0, 0.0]
    inst.free()
