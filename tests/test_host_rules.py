"""FMUs in hosts that misbehave (issue 25 item 5), through FMI as a Python host (FMPy) calls
it: the FMI 2.0 state machine's rules for fmi2Terminate, an error before initialisation
that surfaces at exitInitializationMode at the latest, one Aero2HIL instance per process,
and deserialisation of bytes that are no state: fmi2Error with a message naming the rule,
never fmi2Fatal, and the instance still usable. The scenarios that could crash the host,
or that count the instances of an FMU in the process, run in a process of their own."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from fmu_helpers import FMUInstance
from test_status_codes import status


def errors_with(inst: FMUInstance, needle: str) -> list[str]:
    return [m for m in inst.errors() if needle in m]


# --- fmi2Terminate ------------------------------------------------------------------------
@pytest.mark.parametrize("before", ["instantiated", "initialization"])
def test_terminate_before_initialisation_is_an_error(plant_fmu, before):
    inst = FMUInstance(plant_fmu, f"early_{before}")
    if before == "initialization":
        inst.slave.setupExperiment(startTime=0.0)
        inst.slave.enterInitializationMode()
    assert status(inst.slave.terminate) == "error"
    named = errors_with(inst, f"fmi2Terminate called in {before} mode, before exitInitializationMode")
    assert named and "FMI 2.0 state machine" in named[0], inst.messages
    inst.free()


def test_terminate_twice_is_an_error(plant_fmu):
    inst = FMUInstance(plant_fmu, "twice")
    inst.initialize()
    inst.do_step(0.0, 0.002)
    assert status(inst.slave.terminate) == "ok"
    assert status(inst.slave.terminate) == "error"
    assert errors_with(inst, "fmi2Terminate called after fmi2Terminate: it is allowed only once"), \
        inst.messages
    inst.free()


def test_terminate_after_an_error_is_allowed(controller_fmu):
    # FMI's error state allows fmi2Terminate (and reset, free): a host that cleans up after
    # a rejected value is not told it broke a rule.
    inst = FMUInstance(controller_fmu, "after_error")
    assert status(lambda: inst.set(lambda_theta=-3.0)) == "error"
    assert status(inst.slave.terminate) == "ok"
    inst.free()


def test_do_step_after_terminate_says_so(plant_fmu):
    inst = FMUInstance(plant_fmu, "stepped_after")
    inst.initialize()
    inst.do_step(0.0, 0.002)
    inst.slave.terminate()
    assert status(lambda: inst.do_step(0.002, 0.002)) in ("error", "discard")
    named = errors_with(inst, "doStep called after fmi2Terminate")
    assert named, inst.messages
    assert not errors_with(inst, "before exitInitializationMode"), inst.messages
    inst.free()


# --- an error before initialisation -------------------------------------------------------
def test_a_value_rejected_before_initialisation_fails_exit_initialization(controller_fmu):
    inst = FMUInstance(controller_fmu, "rejected_early")
    assert status(lambda: inst.set(lambda_theta=-3.0)) == "error"
    assert inst.get("lambda_theta") == [float(inst.fmu.variables["lambda_theta"].start)]  # kept
    inst.slave.setupExperiment(startTime=0.0)
    assert status(inst.slave.enterInitializationMode) == "error"
    assert status(inst.slave.exitInitializationMode) == "error"
    named = errors_with(inst, "exitInitializationMode refused")
    assert named and "lambda_theta = -3.0 rejected" in named[0], inst.messages
    # Not at the first step only: and that step is refused too, naming the same value.
    assert status(lambda: inst.do_step(0.0, 0.002)) in ("error", "discard")
    assert any("doStep refused" in m and "lambda_theta" in m for m in inst.errors())
    inst.free()


def test_reset_clears_the_pending_error(controller_fmu):
    inst = FMUInstance(controller_fmu, "rejected_then_reset")
    assert status(lambda: inst.set(lambda_theta=-3.0)) == "error"
    inst.slave.reset()
    inst.initialize(lambda_theta=3.0)
    inst.do_step(0.0, 0.002)
    inst.free()


# --- one Aero2HIL instance per process ----------------------------------------------------
SECOND_HIL = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

md = read_model_description(sys.argv[1])
unzip = extract(sys.argv[1])
messages = []


def logger(_env, name, status, _category, message):
    messages.append((status, (name or b"").decode(), (message or b"").decode()))


callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(logger)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


def instance(name):
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName=name,
                      modelIdentifier=md.coSimulation.modelIdentifier)
    try:
        slave.instantiate(callbacks=callbacks, loggingOn=True)
    except Exception:
        return None
    return slave


first = instance("first")
print("first", first is not None)
second = instance("second")
print("second", second is not None)
print("messages", len([m for m in messages if m[0] >= 3]))
for m in messages:
    print("message", m[0], m[2].replace("\\n", " "))
first.freeInstance()
third = instance("third")
print("third", third is not None)
third.freeInstance()
"""


def test_a_second_hil_instance_in_one_process_is_refused(built_fmus):
    proc = subprocess.run([sys.executable, "-c", SECOND_HIL, str(built_fmus["Aero2HIL"].path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout.splitlines()
    assert "first True" in out and "second False" in out and "third True" in out, proc.stdout
    assert "messages 1" in out, proc.stdout  # one message, naming the rule
    refusal = next(line for line in out if line.startswith("message "))
    assert "canBeInstantiatedOnlyOncePerProcess" in refusal and "'first'" in refusal, refusal


# --- deserialising what is no state -------------------------------------------------------
GARBAGE = """
import json, random, sys
sys.path.insert(0, sys.argv[2])
from fmpy.fmi1 import FMICallException
from fmu_helpers import BuiltFMU, FMUInstance, status_of

fmu = BuiltFMU.load(sys.argv[1], sys.argv[3])


def status(call):
    try:
        call()
    except FMICallException as exc:
        return status_of(exc)
    return "ok"


inst = FMUInstance(fmu, "restored")
inst.initialize(theta_0=0.1)
for k in range(5):
    inst.do_step(k * 0.002, 0.002)
good = inst.slave.serializeFMUstate(inst.slave.getFMUstate())
state = json.loads(good)
rng = random.Random(25)
garbage = [b"", b"not a state", b"\\xff\\xfe\\x00", b"[" * 100000, b"1", b"[]", b'"x"', b"null"]
garbage += [rng.randbytes(rng.randrange(1, 400)) for _ in range(12)]
garbage += [good[:n] for n in (1, 2, 10, len(good) // 3, len(good) // 2, len(good) - 1)]
for name, value in (("theta_true", float("nan")), ("theta_true", 1e300),
                    ("psi_dot_true", float("inf")), ("theta_true", "0.1"), ("Jp", -1.0),
                    ("_time", float("nan")), ("__fmu_state_of__", "Aero2Plant 9 x"),
                    ("_fault", None)):
    changed = dict(state, **{name: value})
    garbage.append(json.dumps(changed).encode())
changed = dict(state)
del changed["theta"]
garbage.append(json.dumps(changed).encode())

before = inst.get("theta_true", "psi_true")
answers = []
for data in garbage:
    answers.append(status(lambda: inst.slave.deSerializeFMUstate(data)))
print("answers", *answers)
print("errors", len(inst.errors()))
print("unchanged", inst.get("theta_true", "psi_true") == before)
inst.do_step(5 * 0.002, 0.002)  # still usable

# With two instances of the FMU the call does not say whose it is: the refused state is
# returned, and setFMUstate refuses it.
other = FMUInstance(fmu, "other")
refused = []
for data in (b"not a state", json.dumps(dict(state, theta_true=float("nan"))).encode()):
    restored = inst.slave.deSerializeFMUstate(data)
    refused.append(status(lambda: inst.slave.setFMUstate(restored)))
    inst.slave.freeFMUstate(restored)
print("refused", *refused)
print("set", any("setFMUstate refused" in m and "theta_true = nan" in m for m in inst.errors()))
inst.do_step(6 * 0.002, 0.002)
good_state = inst.slave.deSerializeFMUstate(good)
print("good", status(lambda: inst.slave.setFMUstate(good_state)))
other.free()
inst.free()
"""


def test_garbage_deserialisation_is_an_error_and_the_instance_lives(plant_fmu, tmp_path):
    helpers = str(__import__("fmu_helpers").__file__).rsplit("/", 1)[0]
    proc = subprocess.run([sys.executable, "-c", GARBAGE, str(plant_fmu.path), helpers,
                           str(tmp_path / "extracted")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines())
    answers = lines["answers"].split()
    assert len(answers) == 35 and set(answers) == {"error"}, answers  # never fatal
    assert int(lines["errors"]) == len(answers)
    assert lines["unchanged"] == "True"
    assert lines["refused"].split() == ["error", "error"]
    assert lines["set"] == "True"
    assert lines["good"] == "ok"


def test_a_state_with_values_the_slave_never_holds_is_refused_in_process():
    from plant_fmu.aero2plant_slave import Aero2Plant
    from pythonfmu.enums import Fmi2Status

    from fmu_slave.state import RefusedState, state_problem

    slave = Aero2Plant(instance_name="p")
    state = slave._get_fmu_state()
    assert state_problem(slave, json.loads(json.dumps(state))) is None
    for name, value in (("theta_true", math.nan), ("theta_true", 1e300), ("_time", math.inf),
                        ("_histories", [[math.nan]]), ("theta_true", True)):
        problem = state_problem(slave, dict(state, **{name: value}))
        assert problem and name in problem, (name, value, problem)
    refused = slave.deserialize_state(b"\x00garbage")
    assert isinstance(refused, RefusedState) and "not a serialised FMU state" in refused.problem
    assert [m.status for m in slave.log_queue] == [Fmi2Status.error]
    assert slave.deserialize_state(json.dumps(state).encode()) == json.loads(json.dumps(state))
