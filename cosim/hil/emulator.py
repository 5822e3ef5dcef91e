"""A virtual Aero 2 in real time over UDP: ``python -m cosim emulator``.

It runs :class:`fmu_src.plant.Aero2Plant` (default set ``aero2_hifi``: rotor lag, yaw
friction) at ``rate`` Hz on an absolute schedule and answers the protocol of
:mod:`fmu_src.device.protocol` on 127.0.0.1 (another address only when asked). Like the
hardware it has

- a watchdog: with no valid command for ``watchdog`` s the motors go to 0 V (and disabled)
  until commands resume;
- its own ±24 V clamp, whatever it is sent;
- encoders (pitch 2880, yaw 4096 counts/rev) and rate channels in counts/s derived from
  them over the preset's ``rate_window`` (:mod:`fmu_src.sensing`), optional rate noise, and one sample of I/O delay (a command is answered with the sample of the last
  tick, and applied from the next tick on);
- a session secret that never goes on the wire: a client asks for a session (hello), the
  emulator answers with the session's nonce (challenge), and acts only on commands whose
  MAC, keyed by its 16-byte secret, is right for that nonce, sequence number and payload
  (a master that starts the emulator hands it the secret over a pipe; one started by hand
  writes it to a file only its user can read, ``fmu_src.device.udp.token_path``), so another
  local process cannot drive the motors, during a session or after it, not even with
  packets captured from one (docs/hil.md says what an attacker can and cannot do);
- one client at a time: while a client is active (until it releases the device or the
  watchdog trips), commands from any other address are dropped; so are stale (not
  increasing, per address) sequence numbers, NaN voltages and every malformed datagram.
  Each drop is counted by reason, and the counters are in the status packet; status
  requests are answered at most :data:`STATUS_PER_SECOND` times a second.

Fault injection for tests: drop a fraction of the commands, delay some replies, stop
answering after some time.
"""
from __future__ import annotations

import hashlib
import hmac
import math
import os
import random
import select
import socket
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Protocol

from cosim.exceptions import ConfigError
from fmu_src.device import protocol
from fmu_src.device.backend import (HARDWARE_V_MAX, PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV,
                                    clamp_voltage, counts_of, rate_counts_of)
from fmu_src.device.udp import DEFAULT_HOST, DEFAULT_PORT
from fmu_src.parameters import load_parameter_set
from fmu_src.plant import initial_state
from fmu_src.unit import Aero2Unit

DROP_REASONS = (*protocol.REASONS, "unauthorized", "old_session", "stale", "other_client",
                "not_finite", "injected", "status_rate", "error")
LOOPBACK = ("127.0.0.1", "::1", "localhost")
MAX_WATCHDOG = 2.0
"""s: the longest a lost client may keep the motors driven."""
STATUS_PER_SECOND = 200.0
"""Status replies the emulator sends at most per second (a token bucket of this many, refilled
at this rate): a flood of status requests is drained and counted, never answered in full."""
MAX_REMEMBERED = 1024
"""Client addresses whose last sequence number is remembered (the oldest is forgotten
first): per-address state stays bounded whatever a flood of ports sends."""
LATE_DRAIN_BUDGET = 0.0005
"""s a tick may spend first on the commands that arrived while the emulator itself was not
running (a busy machine can deschedule it for longer than the watchdog)."""
MAX_RATE = 100_000.0
"""Hz: the fastest model rate (a tick of 10 us); beyond it the loop would only fall behind."""
MAX_SPEED = 1000.0
"""Model seconds per wall second at most: a model step of ``speed / rate`` s beyond a
second's worth would leave the plant's RK4 meaningless and the loop without pause."""
PARENT_CHECK_TICKS = 100
"""Ticks between checks that the parent (``--parent-pid``) still lives."""


@dataclass(frozen=True)
class EmulatorConfig:
    """Settings of the emulator (the command-line options)."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    preset: str = "aero2_hifi"
    rate: float = 500.0
    """Hz of the model and sensor update."""
    watchdog: float = 0.1
    """s without a valid command before the motors are zeroed."""
    speed: float = 1.0
    """Model seconds per wall-clock second (1: real time)."""
    rate_noise: float = 0.0
    """Standard deviation of the noise on the rate channels, counts/s."""
    drop: float = 0.0
    """Fraction of valid commands dropped unanswered (fault injection)."""
    delay_probability: float = 0.0
    """Fraction of replies held back by ``delay`` (fault injection)."""
    delay: float = 0.0
    """s a held-back reply waits."""
    silent_after: float = math.inf
    """s after start from which the emulator stops answering (fault injection)."""
    duration: float = math.inf
    """s after which it exits."""
    seed: int = 0
    parent_pid: int = 0
    """Exit when this process is no longer the parent (0: never)."""
    allow_remote: bool = False
    """Bind an address other than loopback (only when asked, ``--allow-remote``)."""
    token: bytes = b""
    """The session secret commands must carry (empty: a fresh random one, see
    :attr:`Emulator.token`)."""

    def check(self) -> None:
        """Raise :class:`ConfigError` naming the first bad option."""
        if not self.allow_remote and self.host not in LOOPBACK:
            raise ConfigError(f"--host {self.host}: not a loopback address; anyone who reaches "
                              f"it could drive the motors: add --allow-remote to bind it")
        rules = (("rate", 0 < self.rate <= MAX_RATE, f"> 0 and at most {MAX_RATE:g} Hz"),
                 ("watchdog", 0 < self.watchdog <= MAX_WATCHDOG,
                  f"> 0 and at most {MAX_WATCHDOG:g} s (the motors must stop when contact is lost)"),
                 ("speed", 0 < self.speed <= MAX_SPEED, f"> 0 and at most {MAX_SPEED:g}"),
                 ("rate-noise", self.rate_noise >= 0, ">= 0"),
                 ("drop", 0 <= self.drop < 1, "in [0, 1)"),
                 ("delay-probability", 0 <= self.delay_probability <= 1, "in [0, 1]"),
                 ("delay", self.delay >= 0, ">= 0"),
                 ("silent-after", self.silent_after >= 0, ">= 0"),
                 ("duration", self.duration > 0, "> 0"),
                 ("port", 0 <= self.port < 65536, "in 0..65535"))
        for name, ok, rule in rules:
            if not ok:
                raise ConfigError(f"--{name} {getattr(self, name.replace('-', '_'))}: must be {rule}")


@dataclass
class _Session:
    address: tuple[str, int] | None = None
    last_seq: int = 0
    last_command: float = -math.inf
    enabled: bool = False
    applied: tuple[float, float] = (0.0, 0.0)


@dataclass
class EmulatorStats:
    """Counters reported in the status packet."""

    accepted: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    watchdog_trips: int = 0
    last_trip_after: float | None = None
    """s between the last valid command and the watchdog zeroing the motors."""
    max_tick_lateness: float = 0.0
    status_requests: int = 0
    hellos: int = 0
    """Hellos answered with a challenge."""


class TickRecorder(Protocol):
    """What :class:`Emulator` tells an observer of its model (``--log``:
    :class:`cosim.logs.emulator_log.EmulatorLog`)."""

    def add(self, t: float, vp: float, vy: float, pitch_counts: int, yaw_counts: int) -> None:
        """One tick from the first accepted command on: model time s, the voltages driving
        the model over the tick V, the encoders at t as the protocol reports them."""

    def close(self) -> None:
        """The emulator stops."""


class Emulator:
    """The virtual Aero 2. :meth:`serve` runs until :meth:`stop` (or a signal)."""

    def __init__(self, config: EmulatorConfig, recorder: TickRecorder | None = None) -> None:
        config.check()
        self.config = config
        self.recorder = recorder
        try:
            params = load_parameter_set(config.preset)
        except ValueError as exc:
            raise ConfigError(f"--preset {config.preset!r}: {exc}") from None
        self.token = config.token or os.urandom(protocol.TOKEN_SIZE)
        """Only commands signed with it are acted on: another process that can send to the
        port, even while no session is held, cannot drive the motors."""
        self._cookie_key = os.urandom(32)
        self._epoch = 0
        """Counts the sessions ended (released or tripped): a session's nonce is a MAC of
        the client's address and the epoch under :attr:`_cookie_key`, so a hello costs no
        memory and every ended session's nonces are dead."""
        self._tripped_epochs: dict[tuple[str, int], int] = {}
        """Address -> the epoch of its session the watchdog ended, until it is told."""
        self._status_budget = STATUS_PER_SECOND
        self._status_time = time.perf_counter()
        # The protocol carries counts: the encoders are the hardware's, whatever the preset.
        self.unit = Aero2Unit(params.with_values(counts_pitch=PITCH_COUNTS_PER_REV,
                                                 counts_yaw=YAW_COUNTS_PER_REV))
        self.state = initial_state()
        self.offsets = (0, 0)
        self.session = _Session()
        self.stats = EmulatorStats()
        self.rng = random.Random(config.seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((config.host, config.port))
        except OSError as exc:
            self.sock.close()
            raise ConfigError(f"--host/--port {config.host}:{config.port}: {exc}") from None
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self._seq = 0
        self._held: list[tuple[float, tuple[str, int], bytes]] = []
        self._stopping = False
        """Set by :meth:`stop`, never cleared: a stop asked for before :meth:`serve` starts
        (a SIGTERM right after the listening line) is kept, not overwritten."""
        self._ticks = 0
        self._last_seq: OrderedDict[tuple[str, int], int] = OrderedDict()
        self._started = time.perf_counter()
        self._sample = self._measure(0.0)

    # --- model ------------------------------------------------------------------------
    def _measure(self, t: float) -> tuple[int, int, float, float]:
        theta, psi, theta_dot, psi_dot = self.unit.measure(self.state, t)
        pitch, yaw = counts_of(theta, psi)
        rate_p, rate_y = rate_counts_of(theta_dot, psi_dot)
        if self.config.rate_noise > 0:
            rate_p += self.rng.gauss(0.0, self.config.rate_noise)
            rate_y += self.rng.gauss(0.0, self.config.rate_noise)
        return pitch - self.offsets[0], yaw - self.offsets[1], rate_p, rate_y

    def _tick(self, now: float, dt: float) -> None:
        s = self.session
        if s.address is not None and now - s.last_command > self.config.watchdog:
            # Before a trip, what waits on the socket: a command that came while this
            # process was paused is the client's, on time.
            self._drain(time.perf_counter() + LATE_DRAIN_BUDGET)
            s = self.session
        if s.address is not None and now - s.last_command > self.config.watchdog:
            if s.enabled or s.applied != (0.0, 0.0):
                self.stats.watchdog_trips += 1
                self.stats.last_trip_after = now - s.last_command
                self._tripped_epochs[s.address] = self._epoch
                if len(self._tripped_epochs) > MAX_REMEMBERED:
                    self._tripped_epochs.pop(next(iter(self._tripped_epochs)))
                self._end_session()
            else:  # an idle session (motors off) lapses; its client may go on in it
                self.session = _Session()
        vp, vy = self.session.applied
        if self.recorder is not None and self.stats.accepted:
            self.recorder.add(self.model_time, vp, vy, self._sample[0], self._sample[1])
        self.state = self.unit.step(self.state, self.model_time, dt, vp, vy, 0.0, 0.0)
        self._sample = self._measure(self.model_time + dt)

    def _end_session(self) -> None:
        self.session = _Session()
        self._epoch += 1  # every nonce given so far is dead

    def nonce(self, address, epoch: int | None = None) -> bytes:
        """The session nonce of ``address`` in ``epoch`` (default: the current one)."""
        text = f"{address[0]}|{address[1]}|{self._epoch if epoch is None else epoch}"
        return hmac.new(self._cookie_key, text.encode(), hashlib.sha256).digest()[:protocol.NONCE_SIZE]

    # --- packets ----------------------------------------------------------------------
    def _drop(self, reason: str) -> None:
        self.stats.dropped[reason] += 1

    def status(self) -> dict:
        """The counters and the state, as sent in a status packet."""
        s, st = self.session, self.stats
        return {"model_time": self.model_time, "accepted": st.accepted, "dropped": st.dropped,
                "status_requests": st.status_requests, "hellos": st.hellos,
                "watchdog_trips": st.watchdog_trips, "last_trip_after_s": st.last_trip_after,
                "max_tick_lateness_s": st.max_tick_lateness, "enabled": s.enabled,
                # whether a client holds the session, never who: the reply goes to anyone
                "applied_V": list(s.applied), "session_active": s.address is not None,
                "state": list(self.state[:4])}

    def _reply(self, packet: bytes, address, now: float) -> None:
        c = self.config
        if now - self._started >= c.silent_after:
            return
        if c.delay_probability > 0 and self.rng.random() < c.delay_probability:
            self._held.append((now + c.delay, address, packet))
            return
        try:
            self.sock.sendto(packet, address)
        except OSError:
            pass  # the client went away: its commands stop and the watchdog acts

    def _handle(self, packet: bytes, address, now: float) -> None:
        try:
            kind, seq, payload = protocol.decode(packet)
        except protocol.ProtocolError as exc:
            self._drop(exc.reason)
            return
        self._seq += 1
        if kind == protocol.STATUS_REQUEST:
            self.stats.status_requests += 1
            self._status_budget = min(STATUS_PER_SECOND, self._status_budget
                                      + (now - self._status_time) * STATUS_PER_SECOND)
            self._status_time = now
            if self._status_budget < 1.0:
                self._drop("status_rate")
                return
            self._status_budget -= 1.0
            self._reply(protocol.encode_status(self._seq, self.status()), address, now)
            return
        s = self.session
        if kind == protocol.HELLO:
            if s.address is not None and address != s.address:
                self._drop("other_client")  # no nonce while another client drives
                return
            self.stats.hellos += 1
            self._reply(protocol.encode_challenge(self._seq, self.nonce(address)), address, now)
            return
        if kind != protocol.COMMAND:
            self._drop("type")
            return
        nonce, vp, vy, flags, _ = payload
        if not protocol.command_is_signed_by(packet, self.token):
            self._drop("unauthorized")
            return
        # Sequence numbers are remembered per address beyond the session: a command delayed
        # past a watchdog trip must not drive the motors again.
        if seq <= self._last_seq.get(address, 0):
            self._drop("stale")
            return
        if not hmac.compare_digest(nonce, self.nonce(address)):
            tripped = self._tripped_epochs.get(address)
            if tripped is not None and hmac.compare_digest(nonce, self.nonce(address, tripped)):
                # its session ended under it (the watchdog): say so, act on nothing
                self._tripped_epochs.pop(address)
                pitch, yaw, rate_p, rate_y = self._sample
                self._reply(protocol.encode_sensors(self._seq, seq, pitch, yaw, rate_p, rate_y,
                                                    self.model_time, 0.0, 0.0, False, True),
                            address, now)
                return
            self._drop("old_session")
            return
        if s.address is not None and address != s.address:
            self._drop("other_client")
            return
        if not (math.isfinite(vp) and math.isfinite(vy)):
            self._drop("not_finite")
            return
        if self.config.drop > 0 and self.rng.random() < self.config.drop:
            self._drop("injected")
            return
        self._last_seq[address] = seq
        self._last_seq.move_to_end(address)
        if len(self._last_seq) > MAX_REMEMBERED:
            self._last_seq.popitem(last=False)
        release = bool(flags & protocol.FLAG_RELEASE)
        enabled = bool(flags & protocol.FLAG_ENABLE) and not release
        if flags & protocol.FLAG_ZERO_ENCODERS:
            self.offsets = counts_of(*self.state[:2])
        applied = ((clamp_voltage(vp, HARDWARE_V_MAX), clamp_voltage(vy, HARDWARE_V_MAX))
                   if enabled else (0.0, 0.0))
        if release:
            self._end_session()
        else:
            self.session = _Session(address, seq, now, enabled, applied)
        self.stats.accepted += 1
        tripped = self._tripped_epochs.pop(address, None) is not None  # told once
        pitch, yaw, rate_p, rate_y = self._sample
        self._reply(protocol.encode_sensors(self._seq, seq, pitch, yaw, rate_p, rate_y,
                                            self.model_time, applied[0], applied[1], enabled,
                                            tripped), address, now)

    def _serve_until(self, deadline: float) -> None:
        sock = self.sock
        while True:
            now = time.perf_counter()
            if self._held:
                due = [h for h in self._held if h[0] <= now]
                for item in due:
                    self._held.remove(item)
                    try:
                        sock.sendto(item[2], item[1])
                    except OSError:
                        pass
            wait = deadline - now
            if wait <= 0:
                return
            if self._held:
                wait = min(wait, max(0.0, min(h[0] for h in self._held) - now))
            readable, _, _ = select.select([sock], [], [], wait)
            if readable:
                # Drain what is there, but never past the tick (or, when the tick is already
                # late, past the budget): a flood must not starve the model or the watchdog.
                self._drain(max(deadline, time.perf_counter() + LATE_DRAIN_BUDGET))

    def _drain(self, until: float) -> None:
        """Handle the datagrams waiting on the socket, until there are none or ``until``."""
        while time.perf_counter() < until:
            try:
                packet, address = self.sock.recvfrom(protocol.MAX_PACKET + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            try:
                self._handle(packet, address, time.perf_counter())
            except Exception:  # noqa: BLE001 - no datagram may stop the emulator
                self._drop("error")

    # --- main loop ----------------------------------------------------------------------
    @property
    def model_time(self) -> float:
        """Model time, s."""
        return self._ticks * self.config.speed / self.config.rate

    def serve(self) -> None:
        """Run the real-time loop until :meth:`stop`, a signal or ``duration``."""
        c = self.config
        period = 1.0 / c.rate
        dt = c.speed * period
        self._started = start = time.perf_counter()
        k = 0
        try:
            while not self._stopping and k * period < c.duration:
                if c.parent_pid and k % PARENT_CHECK_TICKS == 0 and os.getppid() != c.parent_pid:
                    break  # the process that started us is gone: no one will stop us
                deadline = start + (k + 1) * period
                self._serve_until(deadline)
                now = time.perf_counter()
                self.stats.max_tick_lateness = max(self.stats.max_tick_lateness, now - deadline)
                self._tick(now, dt)
                k += 1
                self._ticks = k
        finally:
            self.session = _Session()
            self.sock.close()
            if self.recorder is not None:
                self.recorder.close()

    def stop(self, *_args) -> None:
        """Ask :meth:`serve` to return (safe from a signal handler), also before it starts."""
        self._stopping = True


