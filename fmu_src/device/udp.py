"""Backend for the project's Aero 2 emulator (``python -m cosim emulator``) over UDP.

One command packet per exchange; the emulator answers each with its latest sensor sample.
A reply that does not come within ``reply_timeout`` is a lost packet (the exchange returns
None and the slave keeps its previous outputs); a reply that comes later is recognised by the
command number it answers and dropped as late. With no reply for ``watchdog_timeout`` the
device is reported lost. The socket is connected, so a dead emulator shows as
``ConnectionRefusedError`` (ICMP port unreachable): treated as silence, the same rule applies.
"""
from __future__ import annotations

import math
import os
import socket
import time
from pathlib import Path

from ..paths import cache_dir
from . import protocol
from .backend import Backend, DeviceError, SensorReading, clamp_voltage

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 18960
"""Port of ``python -m cosim emulator`` when none is given."""
_STOP_PACKETS = 3
"""0 V commands sent on stop: UDP may drop one; the emulator's watchdog covers the rest."""
STATUS_RETRY_S = 0.05
"""How long :func:`query_status` waits for a reply before it asks again (s)."""
TOKEN_ENV = "COSIM_EMULATOR_TOKEN"
"""Environment variable with an emulator's session secret (hex): how a master passes it to
the emulator it starts, and how a user may pass it to a master."""


def token_path(port: int) -> Path:
    """Where an emulator started by hand on ``port`` writes its session secret (readable by
    its user only)."""
    return cache_dir() / f"emulator-{port}.token"


def token_text(secret: bytes) -> str:
    """A token file's content: the secret in hex, then the pid of the emulator that wrote it
    (so that a later one can tell a file left by a killed emulator)."""
    return f"{secret.hex()}\npid {os.getpid()}\n"


def remove_stale_tokens() -> list[Path]:
    """Remove the token files of emulators that are gone (SIGKILL leaves its file behind):
    those whose writer's pid no longer runs. A file without a pid line is left alone.
    Returns the files removed."""
    removed = []
    try:
        paths = sorted(cache_dir().glob("emulator-*.token"))
    except (OSError, RuntimeError):
        return removed
    for path in paths:
        try:
            lines = path.read_text(encoding="ascii").splitlines()
            pid = int(lines[1].removeprefix("pid ")) if len(lines) > 1 else 0
        except (OSError, UnicodeDecodeError, ValueError):
            continue
        if pid > 0 and not _running(pid):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it runs
        return True
    return True


def find_token(address: str, given: str = "") -> bytes:
    """The session secret of the emulator at ``address``: ``given`` (hex), else
    ``$COSIM_EMULATOR_TOKEN``, else the token file of its port.

    Raises
    ------
    DeviceError
        If there is none, or it is not TOKEN_SIZE bytes of hex.
    """
    text = given or os.environ.get(TOKEN_ENV, "")
    source = "the token parameter" if given else f"${TOKEN_ENV}"
    if not text:
        host, port = parse_address(address)
        path = token_path(port)
        try:
            lines = path.read_text(encoding="ascii").splitlines()
            text, source = (lines[0].strip() if lines else ""), str(path)
        except (OSError, RuntimeError, UnicodeDecodeError):
            # The address as resolved: an empty one (the default emulator) read "at :".
            raise DeviceError(f"no session secret for the emulator at {host}:{port}: not in "
                              f"${TOKEN_ENV} nor in {path} (the emulator writes it there when "
                              f"started by hand)") from None
    try:
        token = bytes.fromhex(text)
    except ValueError:
        token = b""
    if len(token) != protocol.TOKEN_SIZE:
        raise DeviceError(f"the session secret in {source} is not {protocol.TOKEN_SIZE} bytes of hex")
    return token


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of ``host:port``, ``:port`` or ``""`` (the default emulator)."""
    if not address:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = address.rpartition(":")
    if not sep:
        host, port = address, str(DEFAULT_PORT)
    try:
        number = int(port)
    except ValueError:
        raise DeviceError(f"emulator address {address!r}: port {port!r} is not a number") from None
    if not 0 < number < 65536:
        raise DeviceError(f"emulator address {address!r}: port {number} out of range")
    return host or DEFAULT_HOST, number


class EmulatorBackend(Backend):
    """The emulator as a device.

    Parameters
    ----------
    address : str
        ``host:port`` of the emulator (default 127.0.0.1:18960).
    watchdog_timeout : float
        s without any reply after which the device counts as lost.
    v_max : float
        Voltage limit, V.
    zero_encoders : bool
        Ask the emulator to zero its encoders on open.
    reply_timeout : float
        s to wait for the reply to one command before counting it lost.
    token : bytes
        The emulator's session secret, the key of every command's MAC; never sent
        (:func:`find_token`).
    """

    name = "emulator"

    def __init__(self, address: str, watchdog_timeout: float, v_max: float,
                 zero_encoders: bool = True, reply_timeout: float = 0.001,
                 token: bytes = bytes(protocol.TOKEN_SIZE)) -> None:
        super().__init__(address, watchdog_timeout, v_max, zero_encoders)
        self.host, self.port = parse_address(address)
        self.token = token
        self.reply_timeout = reply_timeout
        self._sock: socket.socket | None = None
        self._seq = 0
        self._last_reply = 0.0
        self._unanswered_since: float | None = None
        """When the first exchange since the last reply was sent (None: the last one was
        answered). Contact is lost after ``watchdog_timeout`` s of asking unanswered, not of
        silence: a process the machine did not schedule for a while has not lost its
        device (the emulator's own watchdog has stopped the motors meanwhile)."""
        self._round_trip = float("nan")
        self._nonce = bytes(protocol.NONCE_SIZE)

    def open(self) -> None:
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect((self.host, self.port))
        except OSError as exc:
            raise DeviceError(f"emulator at {self.host}:{self.port}: {exc}") from None
        self._sock = sock
        self._seq = 0
        self.stats = type(self.stats)()
        self._last_reply = time.perf_counter()
        self._unanswered_since = None
        deadline = self._last_reply + self.watchdog_timeout
        self._nonce = self._ask_for_session(deadline)
        # The first command carries the encoder reset; repeat it until the emulator answers.
        while True:
            reading = self._send_and_wait(0.0, 0.0, False, self.zero_encoders,
                                          min(self.watchdog_timeout, 0.05))
            if reading is not None:
                return
            if time.perf_counter() > deadline:
                self.safe_stop()
                raise DeviceError(f"no answer from the emulator at {self.host}:{self.port} "
                                  f"within {self.watchdog_timeout:g} s ({self._why_silent()})")

    def _ask_for_session(self, deadline: float) -> bytes:
        """The session's nonce: hello, repeated until the emulator's challenge comes."""
        sock = self._sock
        while time.perf_counter() <= deadline:
            self._seq += 1
            try:
                sock.send(protocol.encode_hello(self._seq))
            except OSError:
                pass  # refused (no emulator): asked again until the deadline
            end = min(deadline, time.perf_counter() + min(self.watchdog_timeout, 0.05))
            while (remaining := end - time.perf_counter()) > 0:
                sock.settimeout(remaining)
                try:
                    packet = sock.recv(protocol.MAX_PACKET + 1)
                    kind, _, payload = protocol.decode(packet)
                except (TimeoutError, OSError, protocol.ProtocolError):
                    continue
                if kind == protocol.CHALLENGE:
                    return payload[0]
        self.safe_stop()
        raise DeviceError(f"no answer from the emulator at {self.host}:{self.port} "
                          f"within {self.watchdog_timeout:g} s ({self._why_silent()})")

    def _why_silent(self) -> str:
        try:
            status = query_status(f"{self.host}:{self.port}", timeout=0.2)
        except DeviceError:
            return "is 'python -m cosim emulator' running there?"
        if status.get("session_active"):
            return "it is driven by another client"
        if status.get("dropped", {}).get("unauthorized"):
            return "it drops commands not signed with its session secret: is the token the right one?"
        return "it answers status requests but not commands"

    def exchange(self, Vp: float, Vy: float, enable: bool = True) -> SensorReading | None:
        if self._sock is None:
            raise DeviceError("device closed")
        self.stats.exchanges += 1
        self._round_trip = math.nan
        if enable:
            Vp, Vy = clamp_voltage(Vp, self.v_max), clamp_voltage(Vy, self.v_max)
        else:
            Vp = Vy = 0.0
        asked = time.perf_counter()
        reading = self._send_and_wait(Vp, Vy, enable, False, self.reply_timeout)
        if reading is None:
            self.stats.lost += 1
            if self._unanswered_since is None:
                self._unanswered_since = asked
            silent = time.perf_counter() - self._unanswered_since
            if silent > self.watchdog_timeout:
                raise DeviceError(f"lost contact with the emulator at {self.host}:{self.port}: "
                                  f"no reply for {silent:.3f} s (watchdog {self.watchdog_timeout:g} s)")
        else:
            self._unanswered_since = None
        return reading

    def _send_and_wait(self, Vp: float, Vy: float, enable: bool, zero: bool,
                       timeout: float) -> SensorReading | None:
        sock = self._sock
        self._seq += 1
        seq = self._seq
        sent = time.perf_counter()
        try:
            sock.send(protocol.encode_command(seq, Vp, Vy, enable, zero, token=self.token,
                                              nonce=self._nonce))
        except OSError:
            return None  # refused (no emulator) or no buffer: silence, judged by the watchdog
        end = sent + timeout
        while True:
            remaining = end - time.perf_counter()
            if remaining <= 0.0:
                return None
            sock.settimeout(remaining)
            try:
                packet = sock.recv(protocol.MAX_PACKET + 1)
            except (TimeoutError, OSError):
                return None
            try:
                kind, _, payload = protocol.decode(packet)
            except protocol.ProtocolError:
                continue
            if kind != protocol.SENSORS:
                continue
            answered = payload[0]
            if answered != seq:
                self.stats.late += 1  # the answer to a command we gave up on
                continue
            now = time.perf_counter()
            self._round_trip = now - sent
            self._last_reply = now
            if payload[8] & protocol.FLAG_WATCHDOG_EXPIRED:
                raise DeviceError(f"the emulator at {self.host}:{self.port} zeroed the motors: "
                                  f"its watchdog expired before this command")
            return SensorReading(payload[1], payload[2], payload[3], payload[4], payload[5])

    def round_trip(self) -> float:
        return self._round_trip

    def safe_stop(self) -> None:
        # The socket is forgotten only after the stop commands went out: an interruption
        # here leaves it set, so a second safe_stop (terminate, the exit hook) sends them.
        sock = self._sock
        if sock is None:
            return
        for _ in range(_STOP_PACKETS):
            self._seq += 1
            try:
                sock.send(protocol.encode_command(self._seq, 0.0, 0.0, False, release=True,
                                                  token=self.token, nonce=self._nonce))
            except OSError:
                break
        try:
            sock.close()
        except OSError:
            pass
        self._sock = None


def query_status(address: str, timeout: float = 1.0) -> dict:
    """The emulator's status packet (counters, applied voltages, state); it does not feed
    the emulator's watchdog, so it can watch a run without changing it.

    Raises
    ------
    DeviceError
        If no status comes within ``timeout`` s.
    """
    host, port = parse_address(address)
    deadline = time.monotonic() + timeout
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            # UDP may lose the request, and the emulator answers a limited number a second
            # (a flood can use them up): ask again until the timeout.
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise socket.timeout("timed out")
                sock.sendto(protocol.encode_status_request(1), (host, port))
                sock.settimeout(min(left, STATUS_RETRY_S))
                try:
                    kind, _, payload = protocol.decode(sock.recv(protocol.MAX_PACKET))
                except socket.timeout:
                    continue
                if kind == protocol.STATUS:
                    return payload
        except (OSError, protocol.ProtocolError) as exc:
            raise DeviceError(f"no status from the emulator at {host}:{port}: {exc}") from None
