"""The emulator as a separate process on 127.0.0.1: protocol, clamping, watchdog, and every
kind of bad datagram (dropped, counted, never moving a motor or stopping the emulator)."""
from __future__ import annotations

import math
import os
import socket
import time

import pytest

from cosim.hil.process import EmulatorProcess
from fmu_src.device import protocol
from fmu_src.device.udp import EmulatorBackend, parse_address, query_status

from fmu_helpers import SCHEDULING_SLACK, WATCHDOG, emulator_token, signed, trust


@pytest.fixture
def emulator(monkeypatch):
    """A fresh emulator process (aero2_hifi, 500 Hz), ended by its id after the test; its
    session secret is this test's (:func:`fmu_helpers.trust`)."""
    with EmulatorProcess("aero2_hifi", WATCHDOG) as process:
        trust(monkeypatch, process)
        yield process


@pytest.fixture
def client(emulator):
    """A UDP socket talking to the emulator."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(parse_address(emulator.address))
    sock.settimeout(1.0)
    yield sock
    sock.close()


def command(sock, seq, vp, vy, enable=True, new_session=False):
    """Send a command (of the socket's session, signed with the secret) and return the sensor
    payload answering it."""
    sock.send(signed(sock, seq, vp, vy, enable, new_session=new_session))
    while True:
        kind, _, payload = protocol.decode(sock.recv(protocol.MAX_PACKET))
        if kind == protocol.SENSORS and payload[0] == seq:
            return payload


def test_emulator_answers_and_clamps_to_24V(emulator, client):
    """A command is answered with counts, rates, a timestamp and the voltages applied;
    100 V is applied as 24 V, and a disabled command applies 0 V."""
    answered, pitch, yaw, rate_p, rate_y, stamp, vp, vy, flags = command(client, 1, 100.0, -100.0)
    assert answered == 1 and (vp, vy) == (24.0, -24.0) and flags & protocol.FLAG_ENABLE
    assert isinstance(pitch, int) and isinstance(yaw, int) and math.isfinite(stamp)
    payload = command(client, 2, 5.0, 5.0, enable=False)
    assert payload[6:8] == (0.0, 0.0) and not payload[8] & protocol.FLAG_ENABLE
    assert query_status(emulator.address)["applied_V"] == [0.0, 0.0]


def test_emulator_plant_moves_under_voltage(emulator, client):
    """Pitch rises under +V on the front motor (thrust gain Kpp > 0): the model runs. The
    rate channel is a count difference over the preset's window: whole counts per window."""
    for seq in range(1, 101):
        payload = command(client, seq, 10.0, 0.0)
        time.sleep(0.002)
    assert payload[1] > 0 and payload[3] >= 0  # pitch counts and rate (counts/s)
    per_window = payload[3] * 0.01  # aero2_hifi's rate_window
    assert per_window == pytest.approx(round(per_window), abs=1e-6)
    command(client, 101, 0.0, 0.0, enable=False)


def test_malformed_packets_are_dropped_and_counted(emulator, client):
    """Oversized, short, foreign, bad checksum, unknown type, stale, NaN voltages, a second
    client's hello, a command of no session the emulator gave and one not signed with the
    secret: each dropped and counted; no voltage applied; the emulator still answers."""
    command(client, 10, 1.0, 1.0)
    good = signed(client, 11, 20.0, 20.0)
    bad = [b"\x00" * (protocol.MAX_PACKET + 100), b"A2", b"XX" + good[2:],
           good[:-1] + bytes([good[-1] ^ 1]), signed(client, 5, 20.0, 20.0),
           signed(client, 12, math.nan, 20.0),
           protocol.encode_sensors(13, 1, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, True, False)]
    for packet in bad:
        client.send(packet)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
        address = parse_address(emulator.address)
        intruder.sendto(protocol.encode_hello(1), address)  # while the session is held
        intruder.sendto(protocol.encode_command(100, 20.0, 20.0, True, token=emulator_token()),
                        address)  # signed, but in no session it was given
        intruder.sendto(protocol.encode_command(101, 20.0, 20.0, True), address)  # no secret
    time.sleep(0.05)
    status = query_status(emulator.address)
    dropped = status["dropped"]
    for reason in ("oversized", "short", "foreign", "checksum", "stale", "not_finite", "type",
                   "other_client", "old_session", "unauthorized"):
        assert dropped[reason] == 1, (reason, dropped)
    assert status["applied_V"] == [1.0, 1.0]  # still the last valid command
    assert status["accepted"] == 1
    assert command(client, 14, 0.0, 0.0, enable=False)[0] == 14


def test_watchdog_zeroes_motors_within_its_timeout(monkeypatch):
    """One command at 10 V, then silence: the motors go to 0 V between the watchdog timeout
    and the timeout plus one tick and scheduling jitter (measured by the emulator itself);
    the session is over: a command delayed past the trip is stale, the next one of that
    session is told the watchdog expired and moves nothing; a new session drives again."""
    watchdog = 0.3  # long enough to see the 10 V before it trips, on a busy machine
    with EmulatorProcess("aero2_hifi", watchdog) as emulator, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        trust(monkeypatch, emulator)
        client.connect(parse_address(emulator.address))
        client.settimeout(1.0)
        _watchdog_trip(emulator, client, watchdog)


def _watchdog_trip(emulator, client, watchdog):
    command(client, 2, 10.0, 10.0)
    assert query_status(emulator.address)["applied_V"] == [10.0, 10.0]
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        status = query_status(emulator.address)
        if status["applied_V"] == [0.0, 0.0]:
            break
        time.sleep(0.01)
    assert status["applied_V"] == [0.0, 0.0] and not status["enabled"]
    assert status["watchdog_trips"] == 1
    trip_after = status["last_trip_after_s"]
    print(f"watchdog zeroed the motors {trip_after * 1e3:.1f} ms after the last command")
    assert watchdog <= trip_after <= watchdog + SCHEDULING_SLACK
    client.send(signed(client, 1, 9.0, 9.0))  # older than the last command
    time.sleep(0.05)
    assert query_status(emulator.address)["dropped"]["stale"] == 1
    payload = command(client, 3, 3.0, 3.0)  # the ended session: told of the trip, once
    assert payload[6:8] == (0.0, 0.0) and payload[8] & protocol.FLAG_WATCHDOG_EXPIRED
    assert query_status(emulator.address)["applied_V"] == [0.0, 0.0]
    client.send(signed(client, 4, 3.0, 3.0))  # and then nothing: its session is dead
    time.sleep(0.05)
    assert query_status(emulator.address)["dropped"]["old_session"] == 1
    payload = command(client, 5, 3.0, 3.0, new_session=True)
    assert payload[6:8] == (3.0, 3.0) and not payload[8] & protocol.FLAG_WATCHDOG_EXPIRED
    command(client, 6, 0.0, 0.0, enable=False)


def test_a_pause_of_the_emulator_itself_is_no_watchdog_trip(emulator, client):
    """The emulator's own process stopped for 3 watchdog periods (SIGSTOP, as a busy machine
    may deschedule it) while a command waits on its socket: on resuming it reads the command
    before it judges the client, so the motors keep their voltage and nothing trips. Silence
    from the client still trips (test above)."""
    import os
    import signal

    command(client, 1, 5.0, 5.0)
    os.kill(emulator.process.pid, signal.SIGSTOP)
    try:
        time.sleep(3 * WATCHDOG)  # the pause: longer than the watchdog, whatever the load
        client.send(signed(client, 2, 6.0, 6.0))
    finally:
        os.kill(emulator.process.pid, signal.SIGCONT)
    while True:  # the reply to the command that waited: the emulator has read it
        kind, _, payload = protocol.decode(client.recv(protocol.MAX_PACKET))
        if kind == protocol.SENSORS and payload[0] == 2:
            break
    assert payload[6:8] == (6.0, 6.0) and not payload[8] & protocol.FLAG_WATCHDOG_EXPIRED
    status = query_status(emulator.address)
    assert status["watchdog_trips"] == 0 and status["applied_V"] == [6.0, 6.0]
    command(client, 3, 0.0, 0.0, enable=False)


def test_release_lets_another_client_in(emulator, client):
    """While a client is active another is dropped; once it releases, the other gets in."""
    command(client, 1, 2.0, 2.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.connect(parse_address(emulator.address))
        other.settimeout(0.2)
        other.send(protocol.encode_hello(1))  # no session while another holds it
        with pytest.raises(TimeoutError):
            other.recv(protocol.MAX_PACKET)
        client.send(signed(client, 2, 0.0, 0.0, False, release=True))
        time.sleep(0.02)
        assert query_status(emulator.address)["session_active"] is False
        assert command(other, 2, 5.0, 5.0)[6:8] == (5.0, 5.0)
        command(other, 3, 0.0, 0.0, enable=False)


def test_fault_injection_drop_everything_answers_nothing(monkeypatch):
    """--drop close to 1 drops commands unanswered (and never applies them)."""
    with EmulatorProcess("aero2", WATCHDOG, ("--drop", "0.999", "--seed", "3")) as emulator:
        trust(monkeypatch, emulator)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.connect(parse_address(emulator.address))
            sock.settimeout(0.02)
            answered = 0
            for seq in range(1, 51):
                sock.send(signed(sock, seq, 5.0, 5.0))
                try:
                    sock.recv(protocol.MAX_PACKET)
                    answered += 1
                except TimeoutError:
                    pass
        status = query_status(emulator.address)
    assert answered <= 2 and status["dropped"]["injected"] >= 48


def test_emulator_rejects_bad_options(tmp_path):
    """A bad option is one line naming it, exit 2."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "cosim", "emulator", "--rate", "-5"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--rate" in proc.stderr


@pytest.mark.parametrize("args, needle", [
    (["--watchdog", "inf"], "--watchdog"),
    (["--watchdog", "5"], "--watchdog"),
    (["--host", "0.0.0.0"], "--allow-remote"),
    # these ran on without end and ignored SIGTERM
    (["--rate", "1e308"], "--rate"),
    (["--speed", "1e308"], "--speed"),
])
def test_unsafe_emulator_options_are_refused(args, needle):
    """No watchdog (inf) or a long one, and a bind beyond loopback without --allow-remote,
    are refused with one line before the emulator listens."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "cosim", "emulator", "--port", "0", *args],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout
    assert proc.stderr.strip().count("\n") == 0 and needle in proc.stderr
    assert "listening" not in proc.stdout


def test_status_tells_no_one_the_clients_address_and_state_per_address_is_bounded(emulator, client):
    """A status reply says whether a session is held, never by whom; and stale-sequence
    state for many source ports stays bounded (the oldest forgotten first)."""
    from cosim.hil.emulator import MAX_REMEMBERED, Emulator, EmulatorConfig

    command(client, 1, 1.0, 1.0)
    status = query_status(emulator.address)
    assert status["session_active"] is True and "client" not in status
    assert not any(":" in str(v) for v in status.values() if isinstance(v, str))
    command(client, 2, 0.0, 0.0, enable=False)
    local = Emulator(EmulatorConfig(port=0))
    try:
        for port in range(MAX_REMEMBERED + 500):
            address = ("127.0.0.1", 20000 + port)
            local._handle(protocol.encode_command(1, 0.0, 0.0, False, release=True,
                                                  token=local.token, nonce=local.nonce(address)),
                          address, 0.0)
        assert len(local._last_seq) == MAX_REMEMBERED
        assert ("127.0.0.1", 20000) not in local._last_seq  # the oldest went first
    finally:
        local.sock.close()


def test_no_command_without_the_session_secret_moves_a_motor(emulator, client):
    """A local process without the secret (none, or a guessed one) is dropped during a
    session, after it is released and while the watchdog holds the motors at 0 V; the
    session itself is never taken."""
    address = parse_address(emulator.address)
    command(client, 1, 2.0, 2.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as hostile:
        for seq, token in enumerate((bytes(16), b"\xff" * 16, bytes(range(16))), start=1):
            hostile.sendto(protocol.encode_command(seq, 24.0, 24.0, True, token=token), address)
        time.sleep(0.05)
        assert query_status(emulator.address)["applied_V"] == [2.0, 2.0]
        command(client, 2, 0.0, 0.0, enable=False)
        client.send(signed(client, 3, 0.0, 0.0, False, release=True))
        time.sleep(0.05)
        for seq in range(10, 60):  # the session is free now: still not the hostile's
            hostile.sendto(protocol.encode_command(seq, 24.0, 24.0, True), address)
        time.sleep(0.05)
    status = query_status(emulator.address)
    assert status["applied_V"] == [0.0, 0.0] and status["session_active"] is False
    assert status["dropped"]["unauthorized"] == 53


def test_stale_sequence_numbers_from_many_ports_lock_no_one_out():
    """A hostile process that sends the largest sequence number from many ports (every
    port a later master might get) leaves no trace: without the secret nothing is
    remembered, and a master on one of those ports starts at sequence 1."""
    from cosim.hil.emulator import Emulator, EmulatorConfig

    local = Emulator(EmulatorConfig(port=0))
    try:
        for port in range(20000, 22000):
            local._handle(protocol.encode_command(0xFFFFFFFF, 24.0, 24.0, True),
                          ("127.0.0.1", port), 0.0)
        assert local.stats.dropped["unauthorized"] == 2000 and not local._last_seq
        local._handle(protocol.encode_command(1, 1.0, 1.0, True, token=local.token,
                                              nonce=local.nonce(("127.0.0.1", 20500))),
                      ("127.0.0.1", 20500), 0.0)
        assert local.stats.accepted == 1 and local.session.address == ("127.0.0.1", 20500)
    finally:
        local.sock.close()


def test_status_requests_are_rate_limited(emulator):
    """A flood of status requests is drained and counted, and answered at most
    STATUS_PER_SECOND times a second (plus the bucket's start)."""
    from cosim.hil.emulator import STATUS_PER_SECOND

    address = parse_address(emulator.address)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as flooder:
        flooder.settimeout(0.0)
        start = time.monotonic()
        for seq in range(3000):
            flooder.sendto(protocol.encode_status_request(seq + 1), address)
            if seq % 10 == 9:  # paced, so that the kernel's buffer does not drop most of it
                time.sleep(0.001)
        elapsed = time.monotonic() - start
        time.sleep(0.2)
        answered = 0
        while True:
            try:
                flooder.recv(protocol.MAX_PACKET)
                answered += 1
            except BlockingIOError:
                break
    status = query_status(emulator.address)  # answered: the bucket refilled meanwhile
    # Of the requests that reached it (the kernel drops some of a flood, and some replies),
    # it answered at most its rate allows, and dropped the rest as status_rate.
    replied = status["status_requests"] - status["dropped"]["status_rate"] - 1
    limit = STATUS_PER_SECOND * (1.0 + elapsed + 0.2) + 1
    assert answered <= replied <= limit, (answered, replied, limit)
    assert status["dropped"]["status_rate"] > replied


def test_an_emulator_started_by_hand_keeps_its_secret_private(tmp_path):
    """It writes its secret to a file only its user can read, and removes it at exit."""
    import os
    import stat
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "COSIM_EMULATOR_TOKEN"}
    env["COSIM_CACHE_DIR"] = str(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "emulator", "--port", "0",
                             "--duration", "3"], stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("emulator listening on "), line
        port = int(line.split()[3].rsplit(":", 1)[1])
        path = tmp_path / f"emulator-{port}.token"
        assert f"session secret in {path}" in line
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        first, writer = path.read_text().splitlines()
        assert len(bytes.fromhex(first)) == protocol.TOKEN_SIZE and writer == f"pid {proc.pid}"
    finally:
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == 0 and not path.exists()


def test_a_client_not_scheduled_for_a_while_has_not_lost_its_device(emulator):
    """Contact is lost after the watchdog's time of asking unanswered, not of silence: a
    client the machine did not run for three watchdogs (an FMU host starved between opening
    the device and its first step) gets its answer, and the emulator's own watchdog had the
    motors at 0 V meanwhile."""
    backend = EmulatorBackend(emulator.address, WATCHDOG, 24.0, token=emulator_token())
    backend.open()
    try:
        time.sleep(3 * WATCHDOG)
        backend.reply_timeout = 1e-6  # the first exchanges go unanswered in time
        for _ in range(3):
            assert backend.exchange(1.0, 1.0) is None
    finally:
        backend.safe_stop()


def test_the_emulator_does_not_overwrite_a_log(tmp_path, capsys):
    from cosim.cli import main
    log = tmp_path / "unit.csv"
    log.write_text("a lab's run\n")
    assert main(["emulator", "--port", "0", "--log", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --log ") and "exists" in err and len(err.splitlines()) == 1
    assert log.read_text() == "a lab's run\n"


def test_an_emulator_started_by_hand_removes_token_files_of_killed_ones(tmp_path, monkeypatch):
    """A token file says which process wrote it; one whose writer is gone (SIGKILL leaves
    it) is removed when the next emulator starts by hand, a live one's is kept."""
    import subprocess
    import sys

    from fmu_src.device.udp import TOKEN_ENV, find_token

    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale, live = tmp_path / "emulator-1.token", tmp_path / "emulator-2.token"
    stale.write_text(f"{'00' * protocol.TOKEN_SIZE}\npid {gone.pid}\n")
    live.write_text(f"{'11' * protocol.TOKEN_SIZE}\npid {os.getpid()}\n")
    env = {k: v for k, v in os.environ.items() if k != TOKEN_ENV}
    emulator = subprocess.Popen([sys.executable, "-m", "cosim", "emulator", "--port", "0",
                                 "--parent-pid", str(os.getpid())],
                                stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = emulator.stdout.readline()
        assert line.startswith("emulator listening on "), line
        address = line.split()[3]
        assert not stale.exists() and live.exists()
        own = tmp_path / f"emulator-{parse_address(address)[1]}.token"
        assert own.read_text().splitlines()[1] == f"pid {emulator.pid}"
        assert len(find_token(address)) == protocol.TOKEN_SIZE  # the first line, the secret
    finally:
        emulator.terminate()
        emulator.wait(timeout=30)
        emulator.stdout.close()


def test_a_started_emulators_secret_is_not_in_its_environment(emulator, client):
    """The master hands the secret over a pipe: /proc/PID/environ (readable by the same user)
    does not have it, and the emulator acts on commands that carry it."""
    from pathlib import Path

    environ = Path(f"/proc/{emulator.process.pid}/environ").read_bytes()
    assert emulator.token.hex().encode() not in environ and b"COSIM_EMULATOR_TOKEN" not in environ
    assert command(client, 1, 2.0, 2.0)[6:8] == (2.0, 2.0)


def test_captured_packets_neither_replay_nor_forge(emulator):
    """Everything a client sent in a session, captured on the way (a UDP proxy the client was
    pointed at, as an attacker on the path would run): the secret is in none of it; after
    the session, the packets replayed from the proxy's own port or from a new one move
    nothing, and a captured command re-voltaged to 24 V (checksum redone) is unauthorized.
    With the secret on the wire (protocol 2), 1,500 of 1,500 replays were accepted."""
    import struct
    import threading
    import zlib

    target = parse_address(emulator.address)
    captured: list[bytes] = []
    proxy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    proxy.bind(("127.0.0.1", 0))
    proxy.settimeout(0.05)
    stop = threading.Event()

    def relay():  # client -> emulator recorded; the emulator's answers back to the client
        client_address = None
        while not stop.is_set():
            try:
                packet, source = proxy.recvfrom(protocol.MAX_PACKET + 1)
            except TimeoutError:
                continue
            if source == target:
                if client_address is not None:
                    proxy.sendto(packet, client_address)
            else:
                client_address = source
                captured.append(packet)
                proxy.sendto(packet, target)

    thread = threading.Thread(target=relay)
    thread.start()
    try:
        backend = EmulatorBackend("127.0.0.1:%d" % proxy.getsockname()[1], WATCHDOG, 24.0,
                                  token=emulator_token(), reply_timeout=0.2)
        backend.open()
        for _ in range(20):
            backend.exchange(5.0, 5.0)
        backend.safe_stop()  # the session ends: released, through the proxy
        end = time.monotonic() + 10  # a bound only: the wait is on the emulator's word
        while query_status(emulator.address)["session_active"]:
            assert time.monotonic() < end, "the release never reached the emulator"
            time.sleep(0.01)
    finally:
        stop.set()
        thread.join()
    accepted = query_status(emulator.address)["accepted"]
    commands = [p for p in captured if protocol.decode(p)[0] == protocol.COMMAND]
    assert len(commands) >= 21 and not any(emulator_token() in p for p in captured)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fresh:
        for packet in commands:
            proxy.sendto(packet, target)  # the session's own address
            fresh.sendto(packet, target)  # another port
        nonce = protocol.decode(commands[-1])[2][0]
        late = protocol.encode_command(10_000, 24.0, 24.0, True, token=b"\x00" * 16, nonce=nonce)
        fresh.sendto(late, target)
        body = commands[-1][:26] + struct.pack("<d", 24.0) + commands[-1][34:-4]
        proxy.sendto(body + struct.pack("<I", zlib.crc32(body)), target)
    proxy.close()
    time.sleep(0.05)
    status = query_status(emulator.address)
    assert status["accepted"] == accepted and status["applied_V"] == [0.0, 0.0]
    assert not status["session_active"]
    dropped = status["dropped"]
    assert dropped["stale"] + dropped["old_session"] >= 2 * len(commands), dropped
    assert dropped["unauthorized"] >= 2, dropped
