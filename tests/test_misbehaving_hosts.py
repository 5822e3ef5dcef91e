"""The FMUs in hosts that break FMI 2.0's rules (issue 25, item 5): what crashed, aborted or
hung the host through pythonfmu's library is refused by the native loader
(``cosim/fmus/loader.c``, "hosts that break FMI's rules") with fmi2Error and one line saying
why, and the instance goes on. Every scenario that crashed runs in a subprocess (the tests'
native host, ``tests/native_host.c``, or a Python host), so that a crash fails its test and
not the test session.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from native_helpers import SIGINT_KEPT, host_plan, logged_errors, run_host

ROOT = Path(__file__).resolve().parent.parent


def host_lines(host, fmu, tmp_path, *then: str) -> tuple[subprocess.CompletedProcess, list[str]]:
    """The host on ``fmu`` alone with the directives ``then``: the process and the lines it
    printed between its first line and its SIGINT line."""
    proc = run_host(host, host_plan([fmu], then=then), tmp_path)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0 and lines[-1] == SIGINT_KEPT, (proc.returncode, proc.stderr[-2000:])
    return proc, lines[1:-1]


# --- one call of an instance at a time ------------------------------------------------------

RACE = """
import os, sys, threading
sys.path.insert(0, {tests!r})
from pathlib import Path
from fmpy.fmi1 import FMICallException
from fmu_helpers import BuiltFMU, FMUInstance, status_of

how, n = sys.argv[1], int(sys.argv[2])
fmu = BuiltFMU.load(Path({fmu!r}), Path({extract!r}))
inst = FMUInstance(fmu, "race")


class Printed(list):
    def append(self, message):
        os.write(2, repr(message).encode() + b"\\n")
        super().append(message)


inst.messages = Printed()
inst.initialize()
slave = inst.slave
# Calls that each log a message: a step at a time the instance is not at, a get of a value
# reference it does not have, a reset (of the instance the other thread steps).
calls = {{"step": lambda k: slave.doStep(1.0 + k * 0.002, 0.002),
          "get": lambda k: slave.getReal([100000]), "reset": lambda k: slave.reset()}}
answers = [[], []]  # one list a thread: a shared count would lose updates


def run(call, answered):
    for k in range(n):
        try:
            calls[call](k)
            answered.append("ok")
        except FMICallException as exc:
            answered.append(status_of(exc))


threads = [threading.Thread(target=run, args=(call, answered))
           for call, answered in zip(how.split("-"), answers)]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
every = answers[0] + answers[1]
print(sorted((status, every.count(status)) for status in set(every)), flush=True)
inst.free()
os._exit(0)  # as the test session leaves (conftest.py): pythonfmu's exit races CPython's
"""


@pytest.mark.parametrize("how", ["step-step", "step-get", "reset-step"])
def test_one_instance_called_from_two_threads_at_once(plant_fmu, tmp_path, how):
    """A Python host (FMPy) calls one instance from two threads at once, 3000 times each,
    with calls that log a message and a logger that prints it, as FMPy's does (the write
    lets the other thread have the GIL in the middle of a call): pythonfmu's library crashed
    (SIGSEGV) with both threads inside it. Now a call that arrives while another of the
    instance is in progress is refused: the process ends normally, every call answers ok or
    error, none fatal."""
    script = tmp_path / "race.py"
    script.write_text(RACE.format(tests=str(Path(__file__).parent), fmu=str(plant_fmu.path),
                                  extract=str(tmp_path / "extracted")))
    proc = subprocess.run([sys.executable, str(script), how, "3000"], capture_output=True,
                          text=True, timeout=600, cwd=ROOT, env={"PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    counts = dict(ast.literal_eval(proc.stdout))
    assert set(counts) <= {"ok", "error"}, counts
    assert sum(counts.values()) == 6000
    refusals = [line for line in proc.stderr.splitlines() if "is in progress" in line]
    assert all("refused: fmi2" in line and "of the same instance is in progress (FMI 2.0 takes "
               "one call of an instance at a time)" in line for line in refusals), refusals[:3]


def test_reset_and_step_from_two_threads_in_a_native_host(host, plant_fmu, tmp_path):
    """In the host with no Python in it, fmi2Reset and fmi2DoStep of one instance from two
    threads at once, 10000 times each (SIGSEGV in 3 of 4 runs before): each call answered
    ok or error, none fatal, and the host exits normally."""
    _, lines = host_lines(host, plant_fmu, tmp_path, "init 0",
                          f"race 0 reset-step 10000 {plant_fmu.vr('theta')}")
    (line,) = lines
    ok, error, fatal = (int(word) for word in line.split(": ")[1].split()[0:6:2])
    assert (ok + error, fatal) == (20000, 0), line


def test_a_call_from_within_the_hosts_logger_is_refused(host, plant_fmu, tmp_path):
    """The host's logger, called with a message of a doStep, calls fmi2GetReal on the same
    instance: refused, saying which call is in progress (made to wait, it would wait for its
    own thread); the doStep's own answer and message are as without it."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0",
                             f"reentrant 0 {plant_fmu.vr('theta')}", "step 0 5 0.002")
    assert lines == ["step 5 0.002: error", "reentrant: error"]
    assert logged_errors(proc)[:2] == [
        "log error logStatusError: fmi2GetReal refused: fmi2DoStep of the same instance is in "
        "progress (FMI 2.0 takes one call of an instance at a time)",
        "log error logStatusError: Aero2Plant: doStep at t = 5.0 s, but the FMU is at t = 0.0 s "
        "(steps must be contiguous)"], proc.stderr


def test_free_instance_from_within_the_hosts_logger_is_ignored(host, plant_fmu, tmp_path):
    """The host's logger frees the instance whose doStep logs: ignored, saying so (it would
    free the instance under the call in progress); the instance goes on, and is freed at the
    host's end."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", "reentrant-free 0",
                             "step 0 5 0.002", "states 0 round-trip")
    assert lines == ["step 5 0.002: error", "states round-trip: ok", "reentrant: ok"]
    assert logged_errors(proc)[0] == (
        "log error logStatusError: fmi2FreeInstance ignored: fmi2DoStep of the same instance is "
        "in progress (FMI 2.0 takes one call of an instance at a time)"), proc.stderr


# --- only what the library handed out ------------------------------------------------------

def test_free_instance_twice_is_ignored_and_the_freed_instance_refused(host, plant_fmu, tmp_path):
    """fmi2FreeInstance of an instance already freed aborted the host (double free); now it
    is ignored, and a call with the freed pointer is refused, each with a line on stderr (a
    freed instance has no logger to say it through)."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", "free-twice 0")
    assert lines == ["free twice: error"]
    said = [line for line in proc.stderr.splitlines() if "is not an instance of Aero2Plant" in line]
    assert len(said) == 2 and said[0].startswith("fmi2FreeInstance: 0x") and said[0].endswith(
        " is not an instance of Aero2Plant (never returned by its fmi2Instantiate, or freed): "
        "ignored"), said
    assert said[1].startswith("fmi2DoStep: ") and said[1].endswith("): refused"), said


def test_null_arrays_are_refused(host, plant_fmu, tmp_path):
    """fmi2Get/Set Real, Integer, Boolean and String of one value with a NULL value-reference
    or value array (pythonfmu read through them: SIGSEGV): each fmi2Error, with a line."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", "null-arrays 0")
    assert lines == ["null arrays: 0 not fmi2Error"]
    errors = logged_errors(proc)
    assert len(errors) == 16, errors
    assert "log error logStatusError: fmi2GetReal refused: vr is NULL and nvr is 1" in errors
    assert "log error logStatusError: fmi2SetString refused: value is NULL and nvr is 1" in errors


STATE_REFUSALS = {
    "garbage-set": "fmi2SetFMUstate refused: FMUstate 0x",
    "garbage-size": "fmi2SerializedFMUstateSize refused: FMUstate 0x",
    "garbage-serialize": "fmi2SerializeFMUstate refused: FMUstate 0x",
    "garbage-free": "fmi2FreeFMUstate refused: *FMUstate 0x",
    "freed-set": "fmi2SetFMUstate refused: FMUstate 0x",
}
"""A state pointer no call returned (SIGSEGV: pythonfmu took it for a Python object), or one
freed (the host hung), and the start of the line refusing it."""


@pytest.mark.parametrize("how", list(STATE_REFUSALS))
def test_a_state_the_instance_did_not_hand_out_is_refused(host, plant_fmu, tmp_path, how):
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", f"states 0 {how}",
                             "step 0 0 0.002")
    assert lines == [f"states {how}: error", "step 0 0.002: ok"]  # and the instance goes on
    (line,) = logged_errors(proc)
    assert line.startswith(f"log error logStatusError: {STATE_REFUSALS[how]}"), line
    assert line.endswith(" is not a state of this instance (not from its fmi2GetFMUstate or "
                         "fmi2DeSerializeFMUstate, or freed)"), line


def test_set_state_of_null_and_a_short_serialisation_are_refused(host, plant_fmu, tmp_path):
    """fmi2SetFMUstate(NULL) ended the instance (fmi2Fatal), and a serialisation given fewer
    bytes than the state has was cut short: both are errors of their call now, and the
    instance goes on."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", "states 0 null-set",
                             "states 0 short-serialize", "step 0 0 0.002")
    assert lines == ["states null-set: error", "states short-serialize: error", "step 0 0.002: ok"]
    errors = logged_errors(proc)
    assert errors[0] == "log error logStatusError: fmi2SetFMUstate refused: FMUstate is NULL"
    assert errors[1].startswith("log error logStatusError: fmi2SerializeFMUstate refused: size ")
    assert errors[1].endswith(" bytes (fmi2SerializedFMUstateSize)"), errors


def test_states_still_make_a_round_trip(host, plant_fmu, tmp_path):
    """What the library hands out it takes: get, size, serialize, deserialize, set and free
    (which sets the state to NULL, as FMI 2.0 says) all ok."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", "states 0 round-trip",
                             "step 0 0 0.002")
    assert lines == ["states round-trip: ok", "step 0 0.002: ok"]
    assert not logged_errors(proc), proc.stderr


# --- steps --------------------------------------------------------------------------------

LIMIT = "s is not between 0 and the FMU's limit of 1000 s"


@pytest.mark.parametrize("t, h, said", [
    ("0", "1e6", f"the communication step size 1000000 {LIMIT}"),
    ("0", "1000.5", f"the communication step size 1000.5 {LIMIT}"),
    ("0", "nan", f"the communication step size nan {LIMIT}"),
    ("0", "inf", f"the communication step size inf {LIMIT}"),
    ("0", "-0.002", f"the communication step size -0.002 {LIMIT}"),
    ("nan", "0.002", "the communication point nan is not finite"),
], ids=["1e6", "just-beyond", "nan", "inf", "negative", "nan-time"])
def test_a_step_beyond_the_limit_is_refused_at_once(host, plant_fmu, tmp_path, t, h, said):
    """doStep(0, 1e6) ran the slave's fixed internal steps for about an hour: a step longer
    than 1000 s, not finite or negative, or at a time that is not finite, is refused before
    the slave sees it, naming the limit, and the instance takes the next step as if it had
    not been asked."""
    proc, lines = host_lines(host, plant_fmu, tmp_path, "init 0", f"step 0 {t} {h}",
                             "step 0 0 0.002")
    assert lines[1] == "step 0 0.002: ok" and lines[0].endswith(": error"), lines
    assert logged_errors(proc) == [f"log error logStatusError: fmi2DoStep refused: {said}"]


# --- instantiation -------------------------------------------------------------------------

def test_instantiate_refuses_a_wrong_guid_and_model_exchange(host, plant_fmu, tmp_path):
    """A GUID that is not the FMU's, no GUID, and fmuType fmi2ModelExchange (pythonfmu read
    neither and returned an instance): NULL after one line each, naming the expected GUID or
    saying that only co-simulation is supported; the right call still gets an instance."""
    hows = ("wrong-guid", "null-guid", "model-exchange", "ok")
    proc, lines = host_lines(host, plant_fmu, tmp_path, *(f"instantiate 0 {how}" for how in hows))
    assert lines == [f"instantiate {how}: NULL" for how in hows[:3]] + ["instantiate ok: instance"]
    guid = plant_fmu.model_description.guid
    assert logged_errors(proc) == [
        f"log error logStatusError: fmi2Instantiate: fmuGUID \"{{not-this-fmus-guid}}\" is not "
        f"this FMU's, {guid} (its modelDescription.xml's guid)",
        f"log error logStatusError: fmi2Instantiate: fmuGUID NULL is not this FMU's, {guid} (its "
        f"modelDescription.xml's guid)",
        "log error logStatusError: fmi2Instantiate: the FMU supports co-simulation only, and "
        "fmuType is fmi2ModelExchange"]


# --- strings -------------------------------------------------------------------------------

def test_a_string_that_is_not_utf8_is_refused(host, plant_fmu, tmp_path):
    """fmi2SetString of Latin-1 bytes ended the instance with fmi2Fatal (pythonfmu failed to
    decode them before the slave saw the value reference, which the FMUs have no String
    variable for): now an error naming the value reference and the byte, and the instance is
    initialised and steps after it."""
    vr = plant_fmu.vr("theta_0")
    proc, lines = host_lines(host, plant_fmu, tmp_path, f"bad-string 0 {vr}", "init 0",
                             "step 0 0 0.002")
    assert lines == ["bad string: error", "step 0 0.002: ok"]
    assert logged_errors(proc) == [f"log error logStatusError: fmi2SetString refused: the value of "
                                   f"value reference {vr} is not UTF-8 (byte 3 is 0xe9)"]
