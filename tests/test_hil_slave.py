"""The Aero2HIL slave: in-process against the emulator process and the Quanser stand-in,
then the built FMU through FMI (its model description, and a run through the master's
FMUSlave). Safety first: every path ends with 0 V and the motors disabled."""
from __future__ import annotations

import math
import os
import signal
import sys
import time
import xml.etree.ElementTree as ET
import zipfile

import pytest
from fmpy.validation import validate_fmu
from plant_fmu.aero2hil_slave import BACKEND, DEADLINE_POLICY, Aero2HIL
from test_slaves_inprocess import errors, vrs

from cosim.hil.process import EmulatorProcess
from cosim.master.slave import FMUSlave, real_array, vr_array
from fmu_slave.guarded import GuardedSlave
from fmu_src.device.udp import query_status

from fmu_helpers import SCHEDULING_SLACK, WATCHDOG, trust

H = 0.002


@pytest.fixture
def emulator(monkeypatch):
    with EmulatorProcess("aero2_hifi", WATCHDOG) as process:
        trust(monkeypatch, process)
        yield process


_CREATED: list[Aero2HIL] = []


@pytest.fixture(autouse=True)
def terminate_slaves():
    """Every slave a test made is terminated, pass or fail: a device left open would make
    the next test's slave refuse to start (one instance per process)."""
    yield
    while _CREATED:
        _CREATED.pop().terminate()


def hil(address: str, backend: str = "emulator", **values) -> tuple[Aero2HIL, dict]:
    """An Aero2HIL slave taken through initialisation (the device opened)."""
    slave = Aero2HIL(instance_name="hil")
    _CREATED.append(slave)
    vr = vrs(slave)
    slave.set_integer([vr["backend"]], [BACKEND.code_of(backend)])
    slave.set_string([vr["address"]], [address])
    for name, value in values.items():
        if name == "deadline_policy":
            slave.set_integer([vr[name]], [DEADLINE_POLICY.code_of(value)])
        else:
            slave.set_real([vr[name]], [value])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave, vr


def steps(slave, vr, n: int, Vp: float = 0.0, Vy: float = 0.0, t0: float = 0.0) -> list[bool]:
    slave.set_real([vr["Vp"], vr["Vy"]], [Vp, Vy])
    return [slave.do_step(t0 + k * H, H) for k in range(n)]


def assert_motors_off(address: str) -> dict:
    status = query_status(address)
    assert status["applied_V"] == [0.0, 0.0] and not status["enabled"], status
    return status


def test_clamps_whatever_the_controller_asks(emulator):
    """100 V with V_max = 5 V, plus a 10 V disturbance: the device gets 5 V."""
    slave, vr = hil(emulator.address, V_max=5.0)
    slave.set_real([vr["dVp"], vr["dVy"]], [10.0, -10.0])
    assert all(steps(slave, vr, 20, Vp=100.0, Vy=-100.0))
    assert query_status(emulator.address)["applied_V"] == [5.0, -5.0]
    assert not errors(slave)
    slave.terminate()
    status = assert_motors_off(emulator.address)
    assert status["watchdog_trips"] == 0  # zeroed by terminate, not by the watchdog


def test_outputs_are_the_sensors_in_radians(emulator):
    """Front motor at 10 V for 0.4 s: pitch goes up (counts converted to rad and rad/s).
    The rate channel counts whole encoder counts over its 10 ms window (aero2_hifi's
    rate_window), so at this speed (about 0.1 rad/s, half a count per window) it reads 0 or
    one count per window."""
    slave, vr = hil(emulator.address)
    assert all(steps(slave, vr, 200, Vp=10.0))
    theta, theta_dot = slave.get_real([vr["theta"], vr["theta_dot"]])
    true_theta = query_status(emulator.address)["state"][0]
    slave.terminate()
    assert theta > 0.005 and theta_dot >= 0
    counts_per_window = theta_dot * 0.01 / (2 * math.pi / 2880)
    assert counts_per_window == pytest.approx(round(counts_per_window), abs=1e-6)
    assert abs(theta - true_theta) < 0.01  # one sample of delay and the encoder's resolution
    assert_motors_off(emulator.address)


def test_fixed_step_and_timing_diagnostics(emulator):
    """Another step size is refused (and stops the motors); lateness, round trip and the
    counters are readable locals."""
    slave, vr = hil(emulator.address)
    slave.set_real([vr["Vp"], vr["Vy"]], [2.0, 0.0])
    trips = []
    for k in range(10):
        assert slave.do_step(k * H, H)
        lateness, round_trip = slave.get_real([vr["lateness"], vr["round_trip"]])
        assert 0.0 <= lateness < 1.0
        trips.append(round_trip)  # nan for an exchange whose reply was lost
    answered = [r for r in trips if not math.isnan(r)]
    assert answered and all(0.0 < r < 1.0 for r in answered)
    missed, lost = slave.get_integer([vr["missed_deadlines"], vr["lost_packets"]])
    assert lost >= len(trips) - len(answered) and 0 <= missed <= 10  # a busy VM may pause
    assert not slave.do_step(10 * H, 2 * H)
    assert any("fixed communication step" in m for m in errors(slave))
    assert_motors_off(emulator.address)
    slave.terminate()


@pytest.mark.parametrize("policy", ["soft", "hard"])
def test_deadline_policy(emulator, policy):
    """A step that begins 10 ms late (5 periods): soft counts it and goes on, hard stops
    the run with 0 V. (A busy machine may add misses of its own: counted, not failed.)"""
    slave, vr = hil(emulator.address, deadline_policy=policy)
    slave.set_real([vr["Vp"]], [2.0])
    k = 0
    for k in range(3):
        if not slave.do_step(k * H, H):
            break
    else:
        time.sleep(0.01)
        k = 3
        ok = slave.do_step(k * H, H)
        assert ok is (policy == "soft")
    missed = slave.get_integer([vr["missed_deadlines"]])[0]
    assert missed >= 1
    if policy == "hard":
        assert missed == 1 and any("deadline missed" in m and "hard" in m for m in errors(slave))
        assert_motors_off(emulator.address)
    else:
        assert not errors(slave)
    slave.terminate()
    assert_motors_off(emulator.address)


def test_rejected_input_stops_the_motors(emulator):
    """A NaN voltage from the controller is refused and the motors stop at once."""
    slave, vr = hil(emulator.address)
    assert all(steps(slave, vr, 10, Vp=4.0))
    slave.set_real([vr["Vp"]], [math.nan])
    assert any("Vp = nan rejected" in m for m in errors(slave))
    assert_motors_off(emulator.address)
    assert not slave.do_step(10 * H, H)


def test_interrupt_inside_any_fmi_call_stops_the_motors(emulator, monkeypatch):
    """Ctrl-C can land in any call into the FMU's Python code (here getReal): the device is
    stopped, the call ends as an FMI error instead of raising into pythonfmu (which crashed
    the host, SIGSEGV), and the next doStep is refused."""
    slave, vr = hil(emulator.address)
    assert all(steps(slave, vr, 10, Vp=4.0))

    def interrupted(*_args):
        raise KeyboardInterrupt
    monkeypatch.setattr(GuardedSlave, "_get", interrupted)
    values = slave.get_real([vr["theta"], vr["psi"]])
    assert len(values) == 2 and all(math.isnan(v) for v in values)
    assert any("get_real: interrupted (Ctrl-C)" in m for m in errors(slave))
    assert_motors_off(emulator.address)
    monkeypatch.undo()
    assert not slave.do_step(10 * H, H)


def test_a_second_run_can_start_right_after_a_clean_stop(emulator):
    """terminate releases the emulator: a new client connects at once (no watchdog wait)."""
    first, vr = hil(emulator.address)
    assert all(steps(first, vr, 5, Vp=1.0))
    first.terminate()
    second, vr = hil(emulator.address)
    assert not errors(second)
    assert all(steps(second, vr, 5, Vp=1.0))


def test_lost_emulator_is_reported_within_the_watchdog_timeout(monkeypatch):
    """The emulator killed mid-run: a doStep fails with "lost contact" no later than the
    watchdog timeout (plus one period) after the kill."""
    with EmulatorProcess("aero2_hifi", WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        slave, vr = hil(emulator.address)
        assert all(steps(slave, vr, 50, Vp=3.0))
        os.kill(emulator.process.pid, signal.SIGKILL)
        emulator.process.wait()
        killed = time.perf_counter()
        k = 50
        while slave.do_step(k * H, H):
            k += 1
            assert time.perf_counter() - killed < 5.0
        detected = time.perf_counter() - killed
    print(f"lost device reported {detected * 1e3:.1f} ms after the kill")
    assert any("lost contact" in m for m in errors(slave))
    assert detected <= WATCHDOG + SCHEDULING_SLACK
    slave.terminate()


def test_no_device_is_a_clear_initialisation_error():
    """Nothing listens on the port: initialisation reports it, naming the address."""
    slave = Aero2HIL(instance_name="hil")
    vr = vrs(slave)
    slave.set_string([vr["address"], vr["token"]], ["127.0.0.1:9", "ab" * 16])
    slave.set_real([vr["watchdog_timeout"]], [0.05])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert any("no answer from the emulator at 127.0.0.1:9" in m for m in errors(slave))
    assert not slave.do_step(0.0, H)


def test_no_session_secret_is_a_clear_initialisation_error(monkeypatch, tmp_path):
    """No token given, none in the environment, no token file for the port: initialisation
    says where it looked, and no command is sent."""
    monkeypatch.delenv("COSIM_EMULATOR_TOKEN", raising=False)
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path))
    for address, where in (("127.0.0.1:9", "127.0.0.1:9"), ("", "127.0.0.1:18960")):
        slave = Aero2HIL(instance_name="hil")
        vr = vrs(slave)
        slave.set_string([vr["address"]], [address])
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        # An empty address is the default emulator's, and is named as such (it read "at :").
        port = where.rpartition(":")[2]
        assert any(f"no session secret for the emulator at {where}:" in m
                   and f"emulator-{port}.token" in m for m in errors(slave)), errors(slave)
        assert not slave.do_step(0.0, H)
        slave.terminate()


def test_bad_parameters_are_rejected():
    slave = Aero2HIL(instance_name="hil")
    vr = vrs(slave)
    slave.set_integer([vr["backend"], vr["deadline_policy"]], [3, 0])
    slave.set_string([vr["backend"]], ["quanser"])  # a choice is an Integer, not a String
    slave.set_real([vr["V_max"], vr["watchdog_timeout"]], [30.0, 0.0])
    messages = " | ".join(errors(slave))
    for name in ("backend = 3", "deadline_policy = 0", "not a String",
                 "V_max = 30.0",
                 "watchdog_timeout = 0.0"):
        assert name in messages


def test_one_instance_per_process(emulator):
    first, _ = hil(emulator.address)
    second, _ = hil(emulator.address)
    assert any("one instance per process" in m for m in errors(second))
    first.terminate()
    second.terminate()


def test_quanser_backend_through_the_slave(hw):
    """backend = quanser against the SDK stand-in: the slave's run is open, 0 V, encoders
    zeroed, watchdog armed; voltages clamped; terminate runs the safe shutdown sequence."""
    hw.ENCODER_COUNTS.update({2: 720, 3: -1024})
    slave, vr = hil("", backend="quanser", V_max=18.0)
    assert not errors(slave)
    assert slave.get_real([vr["theta"], vr["psi"]]) == pytest.approx([math.pi / 2, -math.pi / 2])
    assert all(steps(slave, vr, 3, Vp=50.0, Vy=-1.0))
    writes = [args for name, args in hw.CALLS if name == "write_analog"]
    assert writes[-1][2] == [18.0, -1.0]
    slave.terminate()
    names = [name for name, _ in hw.CALLS]
    assert names[:1] == ["open"] and "watchdog_start" in names
    assert names[-5:] == ["write_analog", "write_digital", "watchdog_stop", "watchdog_clear", "close"]
    assert [args for name, args in hw.CALLS if name == "write_analog"][-1][2] == [0.0, 0.0]


def test_quanser_sdk_missing_is_a_clear_error(monkeypatch):
    for name in [n for n in sys.modules if n.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "quanser", None)
    slave, _ = hil("", backend="quanser")
    assert any("Quanser SDK is not installed" in m for m in errors(slave))


# --- the built FMU ------------------------------------------------------------------------

def test_fmu_validates_and_declares_what_hardware_is(built_fmus):
    fmu = built_fmus["Aero2HIL"]
    assert validate_fmu(str(fmu.path)) == []
    cs = ET.fromstring(zipfile.ZipFile(fmu.path).read("modelDescription.xml")).find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "false"
    assert cs.get("canSerializeFMUstate") == "false"
    assert cs.get("canHandleVariableCommunicationStepSize") == "false"
    assert cs.get("canBeInstantiatedOnlyOncePerProcess") == "true"


def test_fmu_has_exactly_the_plant_interface(built_fmus):
    def interface(fmu):
        return {(v.name, v.causality, v.type, v.unit) for v in fmu.model_description.modelVariables
                if v.causality in ("input", "output")}
    assert interface(built_fmus["Aero2HIL"]) == interface(built_fmus["Aero2Plant"])


def test_fmu_runs_against_the_emulator(built_fmus, emulator):
    """Through FMI (FMPy, the master's FMUSlave): String parameters, 100 steps, terminate."""
    slave = FMUSlave(built_fmus["Aero2HIL"].path, "Aero2HIL")
    try:
        slave.set_start_values({"address": emulator.address, "V_max": 12.0})
        slave.initialize(0.0, None)
        vrs_in = vr_array([slave.variables[n].value_reference for n in ("Vp", "Vy")])
        slave.set_reals(vrs_in, real_array([30.0, 1.0]))
        for k in range(100):
            slave.do_step(k * H, H)
        assert query_status(emulator.address)["applied_V"] == [12.0, 1.0]
        values = slave.get_values(["theta", "lateness", "missed_deadlines"])
        assert math.isfinite(values["theta"]) and values["missed_deadlines"] >= 0
    finally:
        slave.terminate()
        slave.free()
    assert_motors_off(emulator.address)


def test_fmu_reset_and_free_without_terminate_stop_the_motors(built_fmus, emulator):
    """An importer may reset, or free without terminate: neither leaves a motor driven, and
    after a reset the instance can open the device again."""
    slave = FMUSlave(built_fmus["Aero2HIL"].path, "Aero2HIL")
    vrs_in = vr_array([slave.variables[n].value_reference for n in ("Vp", "Vy")])
    try:
        slave.set_start_values({"address": emulator.address})
        slave.initialize(0.0, None)
        slave.set_reals(vrs_in, real_array([6.0, 2.0]))
        for k in range(20):
            slave.do_step(k * H, H)
        assert query_status(emulator.address)["applied_V"] == [6.0, 2.0]
        slave.reset()
        assert_motors_off(emulator.address)
        slave.set_start_values({"address": emulator.address})
        slave.initialize(0.0, None)
        slave.set_reals(vrs_in, real_array([5.0, 1.0]))
        for k in range(20):
            slave.do_step(k * H, H)
        assert query_status(emulator.address)["applied_V"] == [5.0, 1.0]
    finally:
        slave.free()  # no terminate
    status = assert_motors_off(emulator.address)
    assert status["watchdog_trips"] == 0
