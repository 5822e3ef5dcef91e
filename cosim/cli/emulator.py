"""The ``emulator`` command: the real-time Aero 2 emulator on UDP."""
from __future__ import annotations

import math
import os
import signal
import sys
from pathlib import Path

import cosim
from cosim.exceptions import ConfigError
from cosim.hil.emulator import LOOPBACK, Emulator, EmulatorConfig
from cosim.logs.emulator_log import EmulatorLog
from fmu_src.device.udp import TOKEN_ENV, remove_stale_tokens, token_path, token_text


def write_private(path: Path, text: str) -> None:
    """``text`` into ``path``, readable and writable by this user only (0600 from the start,
    never world-readable for a moment)."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    path.unlink(missing_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w", encoding="ascii") as handle:
        handle.write(text)


def register(subparsers) -> None:
    """Add the ``emulator`` command."""
    d = EmulatorConfig()
    p = subparsers.add_parser(
        "emulator", help="run the real-time Aero 2 emulator (UDP)",
        description="A virtual Aero 2 that runs the plant model in real time and answers the "
                    "HIL protocol over UDP (see fmu_src/device/protocol.py).")
    p.add_argument("--host", default=d.host,
                   help=f"address to bind (default {d.host}, loopback; another needs --allow-remote)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a --host beyond loopback: anyone who reaches it can send commands")
    p.add_argument("--port", type=int, default=d.port, help=f"UDP port (default {d.port}; 0: any free)")
    p.add_argument("--preset", default=d.preset, help=f"parameter set name or .toml (default {d.preset})")
    p.add_argument("--rate", type=float, default=d.rate, help=f"model and sensor rate, Hz (default {d.rate:g})")
    p.add_argument("--watchdog", type=float, default=d.watchdog,
                   help=f"s without a command before the motors are zeroed (default {d.watchdog:g})")
    p.add_argument("--speed", type=float, default=d.speed, help="model s per wall s (default 1)")
    p.add_argument("--rate-noise", type=float, default=0.0, help="rate channel noise std, counts/s")
    p.add_argument("--drop", type=float, default=0.0, help="fault: fraction of commands dropped")
    p.add_argument("--delay-probability", type=float, default=0.0,
                   help="fault: fraction of replies delayed by --delay")
    p.add_argument("--delay", type=float, default=0.0, help="fault: delay of those replies, s")
    p.add_argument("--silent-after", type=float, default=math.inf,
                   help="fault: stop answering after this many s")
    p.add_argument("--duration", type=float, default=math.inf, help="exit after this many s")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and fault draws")
    p.add_argument("--log", type=Path, metavar="FILE",
                   help="write what the model applied and measured, from the first command "
                        "on, as a hardware log (docs/twin.md); refused if FILE exists")
    p.add_argument("--parent-pid", type=int, default=0,
                   help="exit when the process of this id is no longer the parent")
    p.add_argument("--token-stdin", action="store_true",
                   help="read the session secret (hex) as the first line of stdin, as a master "
                        "that starts the emulator gives it (never in the environment, which "
                        "/proc shows)")
    p.set_defaults(handler=emulator_command)


def emulator_command(args) -> int:
    """``python -m cosim emulator``."""
    source = "the first line of stdin" if args.token_stdin else f"${TOKEN_ENV}"
    given = sys.stdin.readline().strip() if args.token_stdin else os.environ.pop(TOKEN_ENV, "")
    try:
        token = bytes.fromhex(given) if given else b""
    except ValueError:
        raise ConfigError(f"{source}: the session secret is not hex") from None
    if args.token_stdin and not token:
        raise ConfigError(f"--token-stdin: no session secret on {source}")
    config = EmulatorConfig(args.host, args.port, args.preset, args.rate, args.watchdog,
                            args.speed, args.rate_noise, args.drop, args.delay_probability,
                            args.delay, args.silent_after, args.duration, args.seed,
                            args.parent_pid, args.allow_remote, token)
    emulator = Emulator(config)
    if args.log is not None:
        emulator.recorder = EmulatorLog(args.log, [
            f"producer: ipbsmc-aero2 {cosim.__version__}, python -m cosim emulator "
            f"(format: docs/twin.md)",
            f"plant: the emulator, parameter set {config.preset}, {config.rate:g} Hz",
            "columns: Vp, Vy: the voltages the model was driven by (after the emulator's "
            "clamp and watchdog); theta, psi: the encoders; t: the model's clock"])
    host, port = emulator.address
    secret = "given by the process that started it"
    if not given:  # started by hand: the secret goes where only this user can read it
        remove_stale_tokens()
        path = token_path(port)
        write_private(path, token_text(emulator.token))
        secret = f"in {path}"
    if host not in LOOPBACK:
        print(f"WARNING: the emulator listens on {host}, not loopback (--allow-remote)",
              file=sys.stderr)
    signal.signal(signal.SIGTERM, emulator.stop)
    signal.signal(signal.SIGINT, emulator.stop)
    print(f"emulator listening on {host}:{port} (preset {config.preset}, {config.rate:g} Hz, "
          f"watchdog {config.watchdog:g} s, session secret {secret})", flush=True)
    try:
        emulator.serve()
    finally:
        if not given:
            token_path(port).unlink(missing_ok=True)
    st = emulator.stats
    dropped = sum(st.dropped.values())
    print(f"emulator stopped: {st.accepted} commands, {dropped} dropped, "
          f"{st.watchdog_trips} watchdog trips", flush=True)
    return 0
