"""Honest status codes (issue 15 item 2), through FMI as a Python host (FMPy) calls it: the
call that rejects a value or fails returns fmi2Error itself, with the slave's message; a
call out of FMI's sequence is an error; after fmi2Fatal no call crashes the host and the
instance can still be freed. The native loader (binaries/linux64/<id>.so) maps what the
slave logged to the call's status, so a native host gets the same answers
(tests/test_native_host.py)."""
from __future__ import annotations

import gc
import math

import pytest
from fmpy.fmi1 import FMICallException

from fmu_helpers import FMUInstance, status_of


def status(call) -> str:
    """The FMI status name of what ``call()`` (an FMPy call) returned: "ok" or its failure."""
    try:
        call()
    except FMICallException as exc:
        return status_of(exc)
    return "ok"



def test_a_rejected_value_is_an_error_of_the_set_call(controller_fmu):
    inst = FMUInstance(controller_fmu, "rejected")
    assert status(lambda: inst.set(lambda_theta=-3.0)) == "error"
    assert any("lambda_theta = -3.0 rejected" in m for m in inst.errors()), inst.messages
    inst.free()


def test_a_nan_input_is_an_error_of_the_set_call(plant_fmu):
    inst = FMUInstance(plant_fmu, "nan")
    inst.initialize()
    assert status(lambda: inst.set(Vp=math.nan)) == "error"
    inst.free()


@pytest.mark.parametrize("call, named", [
    (lambda i: i.slave.exitInitializationMode(), "exitInitializationMode called in step mode"),
    (lambda i: i.slave.enterInitializationMode(), "enterInitializationMode called in step mode"),
    (lambda i: i.slave.setupExperiment(startTime=0.0), "setupExperiment called in step mode"),
])
def test_a_call_out_of_sequence_is_an_error(plant_fmu, call, named):
    inst = FMUInstance(plant_fmu, "sequence")
    inst.initialize()
    assert status(lambda: call(inst)) == "error"
    assert any(named in m for m in inst.errors()), inst.messages
    inst.free()


def test_a_failed_initialisation_is_an_error_of_exit_initialization(built_fmus):
    # Aero2HIL with no emulator to talk to: the device cannot be reached.
    inst = FMUInstance(built_fmus["Aero2HIL"], "no_device")
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    assert status(inst.slave.exitInitializationMode) == "error"
    assert inst.errors(), inst.messages
    inst.free()


def test_after_fatal_no_call_crashes_and_free_works(plant_fmu, controller_fmu):
    inst = FMUInstance(plant_fmu, "fatal")
    inst.initialize()
    # GuardedSlave raises nothing into pythonfmu (bytes that are no state are an error:
    # tests/test_host_rules.py); a slave method that raises is what pythonfmu ends with
    # fmi2Fatal.
    slave = next(o for o in gc.get_objects() if type(o).__name__ == "Aero2Plant"
                 and vars(o).get("instance_name") == "fatal")

    def broken(_vrs):
        raise RuntimeError("broken slave")

    slave.get_boolean = broken
    assert status(lambda: inst.slave.getBoolean([0])) == "fatal"
    # Every later call is refused, saying so under the instance's name, and the host lives.
    for call in (lambda: inst.do_step(0.0, 0.002), inst.slave.terminate, inst.slave.reset):
        assert status(call) == "error"
    refusals = [m for m in inst.errors() if "refused: the instance returned fmi2Fatal" in m]
    assert len(refusals) == 3, inst.messages
    inst.free()
    # The process still runs other instances.
    other = FMUInstance(controller_fmu, "after")
    other.initialize()
    other.do_step(0.0, 0.002)
    other.free()
