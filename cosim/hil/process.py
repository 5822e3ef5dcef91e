"""The emulator as a child process of the master, on a free loopback port."""
from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import time

from cosim.exceptions import FMUError
from fmu_src.device.protocol import TOKEN_SIZE
from fmu_src.device.udp import TOKEN_ENV

EMULATOR_START_TIMEOUT = 30.0
"""s to wait for a started emulator to say it listens."""


class EmulatorProcess:
    """``python -m cosim emulator`` as a child process on a free loopback port.

    Use as a context manager; :attr:`address` is ``127.0.0.1:PORT`` once it listens. On exit
    the process (only this one, by its id) gets SIGTERM, then SIGKILL if it does not end.
    """

    def __init__(self, preset: str = "aero2_hifi", watchdog: float = 0.1,
                 extra_args: tuple[str, ...] = ()) -> None:
        # --parent-pid: it is in a session of its own (Ctrl-C is for the master, which stops
        # it), so it must notice by itself when the master dies.
        self.args = [sys.executable, "-m", "cosim", "emulator", "--host", "127.0.0.1",
                     "--port", "0", "--preset", preset, "--watchdog", repr(watchdog),
                     "--parent-pid", str(os.getpid()), "--token-stdin", *extra_args]
        self.process: subprocess.Popen | None = None
        self.address = ""
        self.token = os.urandom(TOKEN_SIZE)
        """The session secret, given to the emulator privately (a pipe to its stdin, not its
        environment, which /proc/PID/environ shows) and to the run's HIL slave (a parameter):
        no other process learns it."""
        self.output: list[str] = []

    def __enter__(self) -> "EmulatorProcess":
        env = {k: v for k, v in os.environ.items() if k != TOKEN_ENV}
        self.process = subprocess.Popen(self.args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True,
                                        start_new_session=True, env=env)
        self.process.stdin.write(self.token.hex() + "\n")
        self.process.stdin.close()
        selector = selectors.DefaultSelector()
        selector.register(self.process.stdout, selectors.EVENT_READ)
        end = time.monotonic() + EMULATOR_START_TIMEOUT
        try:
            while time.monotonic() < end:
                if not selector.select(timeout=end - time.monotonic()):
                    break
                line = self.process.stdout.readline()
                if not line:
                    break
                self.output.append(line.rstrip())
                if line.startswith("emulator listening on "):
                    self.address = line.split()[3]
                    return self
        finally:
            selector.close()
        self.stop()
        raise FMUError("the emulator did not start: " + (" | ".join(self.output) or "no output"))

    def stop(self) -> None:
        """End the process (idempotent)."""
        process, self.process = self.process, None
        if process is None:
            return
        if process.poll() is None:
            try:
                os.kill(process.pid, signal.SIGTERM)
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            except ProcessLookupError:
                pass
        if process.stdout is not None:
            self.output += [line.rstrip() for line in process.stdout.read().splitlines()]
            process.stdout.close()

    def __exit__(self, *exc_info) -> None:
        self.stop()
