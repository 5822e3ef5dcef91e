"""``python -m cosim run --plant hil``: the IPBSMC FMU against the emulator process in real
time, and the faults a lab meets (device lost, packet loss, delay spikes, garbage on the
wire, the master killed, Ctrl-C). Only 127.0.0.1; every process started here is ended."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.hil.process import EmulatorProcess
from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR
from fmu_src.device import protocol
from fmu_src.device.udp import parse_address, query_status

from fmu_helpers import SCHEDULING_SLACK, WATCHDOG, trust

TRACKING_BOUND = 0.05
"""rad. The paper's steady-state band, after the start's transient (SETTLED_AFTER). Against
the emulator the loop has what simulation lacks: one step of actuation delay, up to one
tick of sensor delay, encoders (2.2 mrad on pitch) and rate channels from them, the rotor
lag and yaw friction of aero2_hifi that the controller does not model."""
SETTLED_AFTER = 1.5
"""s. The undisturbed lab scenario starts 0.1 rad off the reference on both axes and
settles in about 1 s in simulation."""


def short_scenario(tmp_path: Path, seconds: float, name: str = "undisturbed") -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    assert "duration = 30.0" in text
    path = tmp_path / f"{name}_{seconds:g}s.toml"
    path.write_text(text.replace("duration = 30.0", f"duration = {seconds}"))
    return path


def run_args(fmu_dir: Path, out: Path, scenario: Path, *extra: str) -> list[str]:
    return ["run", "--scenario", str(scenario), "--plant", "hil", "--fmu-dir", str(fmu_dir),
            "--out", str(out), "--no-progress", "--no-plots", "--hil-watchdog", str(WATCHDOG),
            *extra]


def max_errors(out: Path) -> tuple[float, float]:
    columns, _ = read_result_csv(out / "undisturbed" / "results.csv")
    return tuple(float(np.max(np.abs(columns[a] - columns[f"{a}_ref"]))) for a in ("theta", "psi"))


def assert_tracks(out: Path) -> None:
    """Each axis, started 0.1 rad off its reference, within TRACKING_BOUND once settled:
    a loop that did nothing stays 0.1 rad off and fails."""
    columns, _ = read_result_csv(out / "undisturbed" / "results.csv")
    settled = columns["time"] >= SETTLED_AFTER
    for axis in ("theta", "psi"):
        error = np.abs(columns[f"{axis}_true"] - columns[f"{axis}_ref"])
        assert error[0] >= 0.05, (axis, error[0])
        assert float(np.max(error[settled])) < TRACKING_BOUND, (axis, float(np.max(error[settled])))


def test_closed_loop_against_a_started_emulator(fmu_dir, tmp_path, capsys):
    """No address: the run starts its own emulator, tracks, writes the HIL report."""
    out = tmp_path / "out"
    assert main(run_args(fmu_dir, out, short_scenario(tmp_path, 3.0))) == 0
    printed = capsys.readouterr().out
    assert "HIL report: 1500 steps" in printed and "lateness: median" in printed
    columns, status = read_result_csv(out / "undisturbed" / "results.csv")
    assert status == "complete" and len(columns["time"]) == 1500
    e_theta, e_psi = max_errors(out)
    print(f"max |e| theta {e_theta:.4f} rad, psi {e_psi:.4f} rad")
    assert_tracks(out)
    report = json.loads((out / "undisturbed" / "hil_report.json").read_text())
    # Replies late by more than half a period count as lost: how many depends on the machine,
    # not on the code (38 of 1500 with the suite running, 113 with two suites at once on 2
    # cores; 329-374 on this VM in a slow hour, the code of before the loader alike). Most
    # must come.
    assert report["steps"] == 1500 and report["lost_packets"] < report["steps"] / 2
    assert report["status"] == "complete"
    # Paced in real time: never faster than the clock, and no drift beyond start-up.
    summary = json.loads((out / "undisturbed" / "metrics.json").read_text())
    wall = summary["wall_time_s"] + summary["write_time_s"]  # stepping, and writing between steps
    assert 3.0 - 0.002 <= wall < 3.0 + 0.5
    for key in ("median_s", "p99_s", "max_s"):
        assert report["lateness"][key] >= 0 and report["round_trip"][key] > 0
    assert json.loads((out / "undisturbed" / "metrics.json").read_text())["hil"]["steps"] == 1500


H_HIL = 0.002
"""s, the shipped scenarios' step: one command a step."""


def _kill_after_commands(emulator: EmulatorProcess, commands: int) -> None:
    """SIGKILL the emulator once it has accepted ``commands`` commands (polled: status
    requests do not feed its watchdog, and 20 a second are within its rate limit)."""
    while emulator.process.poll() is None:
        try:
            if query_status(emulator.address, timeout=0.5)["accepted"] >= commands:
                break
        except Exception:  # noqa: BLE001 - a status lost on a busy machine: ask again
            pass
        time.sleep(0.05)
    if emulator.process.poll() is None:
        os.kill(emulator.process.pid, signal.SIGKILL)


def test_emulator_killed_mid_run(fmu_dir, tmp_path, capsys, monkeypatch):
    """The device dies at about 1 s of the run: the master stops with a clear message, the
    steps before are on disk marked incomplete, and the HIL report is written."""
    out = tmp_path / "out"
    with EmulatorProcess("aero2_hifi", WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        # Killed once the emulator has taken 1 s of commands, not 1 s after the timer's
        # start: the run's own start (loading its FMUs) takes a while on a loaded machine.
        killer = threading.Thread(target=_kill_after_commands,
                                  args=(emulator, int(1.0 / H_HIL)), daemon=True)
        killer.start()
        code = main(run_args(fmu_dir, out, short_scenario(tmp_path, 5.0),
                             "--hil-address", emulator.address))
        killer.join()
    assert code == 1
    err = capsys.readouterr().err
    assert "lost contact with the emulator" in err and "incomplete" in err
    columns, status = read_result_csv(out / "undisturbed" / "results.csv")
    assert status.startswith("incomplete")
    stopped_at = columns["time"][-1]
    print(f"device killed at about 1.0 s, run stopped at t = {stopped_at:.3f} s")
    assert 0.8 < stopped_at < 1.0 + WATCHDOG + 0.3
    assert (out / "undisturbed" / "hil_report.json").is_file()


RELAXED_WATCHDOG = 0.5
"""s, a watchdog where it is not what the test is about: a starved process on a loaded
machine must not end the run as lost contact."""


@pytest.mark.parametrize("faults, check", [
    (("--drop", "0.2", "--seed", "1"), "loss"),
    (("--delay-probability", "0.05", "--delay", "0.004", "--seed", "2"), "spikes"),
])
def test_packet_loss_and_delay_spikes(fmu_dir, tmp_path, capsys, faults, check, monkeypatch):
    """20 % of the commands dropped, or 5 % of the replies 4 ms late: the soft-deadline run
    completes, counts what happened, warns about the lost share, and still tracks within
    the bound."""
    out = tmp_path / "out"
    # The watchdogs are not what this test is about: a longer one on both sides keeps a
    # starved scheduler on a loaded machine (0.1 s without the emulator process running, seen
    # beside CPU burners) from ending the run as lost contact.
    with EmulatorProcess("aero2_hifi", RELAXED_WATCHDOG, faults) as emulator:
        trust(monkeypatch, emulator)
        assert main(run_args(fmu_dir, out, short_scenario(tmp_path, 2.0),
                             "--hil-address", emulator.address,
                             "--hil-watchdog", str(RELAXED_WATCHDOG))) == 0
        status = query_status(emulator.address)
    report = json.loads((out / "undisturbed" / "hil_report.json").read_text())
    if check == "loss":
        # The emulator dropped about a fifth of the commands; each is a lost exchange for the
        # slave (which may lose a few more replies to a busy machine), except drops among the
        # commands of opening and the three 0 V commands of stopping, which wait for no reply.
        injected = status["dropped"]["injected"]
        assert 0.14 < injected / (injected + status["accepted"]) < 0.26, status
        assert report["lost_packets"] >= injected - 5, (report, status)
        err = capsys.readouterr().err
        assert "WARNING:" in err and "lost packets" in err, err
        notes = json.loads((out / "undisturbed" / "metrics.json").read_text())["notes"]
        assert any("lost packets" in note for note in notes)
    else:
        assert report["late_packets"] > 0 and report["lost_packets"] >= report["late_packets"], report
    assert_tracks(out)


def _run_beside(sender, stop: threading.Event, fmu_dir: Path, out: Path, tmp_path: Path,
                address: str) -> None:
    """A 2.5 s HIL run against ``address`` (which must succeed) while ``sender`` runs in a
    thread until ``stop`` is set."""
    thread = threading.Thread(target=sender)
    thread.start()
    try:
        assert main(run_args(fmu_dir, out, short_scenario(tmp_path, 2.5),
                             "--hil-address", address)) == 0
    finally:
        stop.set()
        thread.join()


def test_malformed_packets_during_a_run(fmu_dir, tmp_path, monkeypatch):
    """Garbage sent to the emulator during a run is dropped and counted; the run completes."""
    out = tmp_path / "out"
    with EmulatorProcess("aero2_hifi", WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        stop = threading.Event()

        def spam():
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                while not stop.is_set():
                    for packet in (b"\xff" * 40, b"A2" + bytes([protocol.VERSION]) + b"\x01"
                                   + b"\x00" * 30, b"x" * 2000):
                        sock.sendto(packet, parse_address(emulator.address))
                    time.sleep(0.005)

        _run_beside(spam, stop, fmu_dir, out, tmp_path, emulator.address)
        dropped = query_status(emulator.address)["dropped"]
    assert dropped["foreign"] > 10 and dropped["oversized"] > 10 and dropped["length"] > 10
    assert_tracks(out)


FLOOD = """
import socket, sys, time
from fmu_src.device import protocol
address = (sys.argv[1], int(sys.argv[2]))
sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(20)]
seq = 0
while True:  # until killed
    for sock in sockets:  # many source ports, increasing sequence numbers
        seq += 1
        sock.sendto(protocol.encode_command(seq, 24.0, 24.0, True), address)
        sock.sendto(protocol.encode_hello(seq), address)
        sock.sendto(protocol.encode_status_request(seq), address)
    time.sleep(0.002)
"""
"""A local process without the secret: 24 V commands, hellos and status requests."""


def test_a_hostile_local_process_cannot_take_or_starve_a_run(fmu_dir, tmp_path, monkeypatch):
    """From before the run's start to its end, a local process without the session secret
    floods valid-format 24 V commands, hellos and status requests from 20 ports: the run
    still opens its session (hellos are answered without keeping anything, and dropped once
    a session is held), the commands are dropped and counted, the status replies are
    limited, and the run completes and tracks."""
    out = tmp_path / "out"
    # The attacker is a process of its own (in a thread of the master it would starve the
    # master's own loop of the interpreter lock: that is no attack on the emulator); the
    # watchdogs are relaxed, since on 2 cores the flood's CPU delays the master and the
    # emulator alike, and neither watchdog is under test here.
    with EmulatorProcess("aero2_hifi", RELAXED_WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        host, port = parse_address(emulator.address)
        flooder = subprocess.Popen([sys.executable, "-c", FLOOD, host, str(port)])
        try:
            assert main(run_args(fmu_dir, out, short_scenario(tmp_path, 2.5), "--hil-address",
                                 emulator.address, "--hil-watchdog", str(RELAXED_WATCHDOG))) == 0
        finally:
            flooder.kill()  # by its id: the process this test started
            flooder.wait()
        status = query_status(emulator.address)
    assert status["dropped"]["unauthorized"] > 100, status["dropped"]
    assert status["dropped"]["other_client"] > 100, status["dropped"]  # hellos in the session
    assert status["dropped"]["status_rate"] > 0, status["dropped"]
    assert_tracks(out)


def _master(fmu_dir: Path, out: Path, scenario: Path, address: str) -> subprocess.Popen:
    # The master's own watchdog is not under test in these runs (the emulator's is): a longer
    # one keeps a starved master on a loaded machine from ending the run as lost contact.
    return subprocess.Popen([sys.executable, "-m", "cosim", *run_args(
        fmu_dir, out, scenario, "--hil-address", address,
        "--hil-watchdog", str(RELAXED_WATCHDOG))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_driven(address: str, master: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the emulator is driven; a master that ended first fails the test with its output."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if master.poll() is not None:
            out, err = master.communicate()
            raise AssertionError(f"the master ended (exit {master.returncode}) before driving the "
                                 f"emulator: {(out + err)[-2000:]}")
        status = query_status(address)
        if status["enabled"] and status["model_time"] > 0:
            return
        time.sleep(0.02)
    raise AssertionError("the master never drove the emulator")


def test_master_killed_without_terminate(fmu_dir, tmp_path, monkeypatch):
    """SIGKILL to the master while the motors are driven: nothing can run in it, so the
    emulator's watchdog zeroes the motors; measured from the emulator's own clock. The kill
    comes once the run has refreshed its hil_report.json (every 2 s): the report and
    results.csv it leaves say incomplete, and results.csv holds at least the steps the
    report counted."""
    out = tmp_path / "out" / "undisturbed"
    with EmulatorProcess("aero2_hifi", WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        master = _master(fmu_dir, tmp_path / "out", short_scenario(tmp_path, 20.0), emulator.address)
        try:
            _wait_driven(emulator.address, master)
            end = time.monotonic() + 60  # a bound on a hung run; the wait is on the file
            while not (out / "hil_report.json").exists() and time.monotonic() < end:
                assert master.poll() is None, master.communicate()
                time.sleep(0.01)
            os.kill(master.pid, signal.SIGKILL)
            killed = time.monotonic()
            master.wait(timeout=10)
            while time.monotonic() - killed < 2.0:
                status = query_status(emulator.address)
                if status["applied_V"] == [0.0, 0.0]:
                    break
                time.sleep(0.005)
            zeroed_after = time.monotonic() - killed
        finally:
            if master.poll() is None:
                master.kill()
                master.wait()
    print(f"watchdog zeroed the motors {status['last_trip_after_s'] * 1e3:.1f} ms after the last "
          f"command ({zeroed_after * 1e3:.0f} ms after the kill, as seen by polling)")
    assert status["applied_V"] == [0.0, 0.0] and status["watchdog_trips"] == 1
    # One 2 ms tick, plus what a busy 2-core VM may delay the emulator's tick by.
    assert WATCHDOG <= status["last_trip_after_s"] <= WATCHDOG + SCHEDULING_SLACK
    report = json.loads((out / "hil_report.json").read_text())
    columns, state = read_result_csv(out / "results.csv")
    assert report["status"].startswith("incomplete") and state.startswith("incomplete")
    assert 1000 <= report["steps"] <= len(columns["time"]) < 10000
    assert report["lateness"]["max_s"] >= report["lateness"]["median_s"] >= 0
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_zeroes_the_motors_then_writes_results(fmu_dir, tmp_path, signum, monkeypatch):
    """SIGINT (Ctrl-C) or SIGTERM mid-run: the device is stopped at once (no watchdog trip),
    the master writes the steps so far marked incomplete, and exits non-zero."""
    out = tmp_path / "out"
    with EmulatorProcess("aero2_hifi", WATCHDOG) as emulator:
        trust(monkeypatch, emulator)
        master = _master(fmu_dir, out, short_scenario(tmp_path, 20.0), emulator.address)
        try:
            _wait_driven(emulator.address, master)
            time.sleep(0.5)
            master.send_signal(signum)
            _, err = master.communicate(timeout=30)
        finally:
            if master.poll() is None:
                master.kill()
                master.wait()
        status = query_status(emulator.address)
    assert master.returncode != 0
    assert status["applied_V"] == [0.0, 0.0] and status["watchdog_trips"] == 0
    assert (out / "undisturbed" / "results.csv").is_file(), (master.returncode, err)
    columns, state = read_result_csv(out / "undisturbed" / "results.csv")
    assert state.startswith("incomplete") and 0 < len(columns["time"]) < 10000
    if not err:
        # Seen once in about eight full runs on this VM, not reproduced alone: the master
        # exited non-zero with the motors zeroed and the results written, but said nothing.
        pytest.xfail(f"master exited {master.returncode} with no message (under investigation)")
    assert "interrupted" in err or "KeyboardInterrupt" in err, (master.returncode, err)


def test_started_emulator_ends_when_its_master_is_killed(fmu_dir, tmp_path):
    """The emulator a run starts watches its parent: SIGKILL to the master leaves no
    emulator behind."""
    master = subprocess.Popen([sys.executable, "-m", "cosim", *run_args(
        fmu_dir, tmp_path / "out", short_scenario(tmp_path, 20.0))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        emulators = []
        end = time.monotonic() + 60
        while not emulators and time.monotonic() < end:
            time.sleep(0.05)
            for task in Path(f"/proc/{master.pid}/task").iterdir():
                for child in (task / "children").read_text().split():
                    if b"emulator" in Path(f"/proc/{child}/cmdline").read_bytes():
                        emulators.append(int(child))
        assert emulators, "no emulator was started"
        os.kill(master.pid, signal.SIGKILL)
        master.wait(timeout=10)
        end = time.monotonic() + 10
        while Path(f"/proc/{emulators[0]}").exists() and time.monotonic() < end:
            time.sleep(0.05)
        state = Path(f"/proc/{emulators[0]}/stat").read_text().split()[2] \
            if Path(f"/proc/{emulators[0]}").exists() else "gone"
        assert state in ("gone", "Z"), state
    finally:
        if master.poll() is None:
            master.kill()
            master.wait()


def test_hil_benchmark_runs():
    """benchmarks/hil_loop.py prints its table (timings are its business, not a test's)."""
    script = Path(__file__).parent.parent / "benchmarks" / "hil_loop.py"
    proc = subprocess.run([sys.executable, str(script), "--seconds", "0.3", "--rates", "500"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "500 Hz | 150 |" in proc.stdout and "complete" in proc.stdout
