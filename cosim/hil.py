"""Hardware in the loop on the master's side: the emulator process the run starts, the
observer that records the HIL slave's timing, and the HIL report.

A plant slave is a device in the loop when it declares the HIL diagnostics
(:data:`TIMING_LOCALS` and :data:`COUNTERS`), as ``Aero2HIL`` does.
"""
from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ConfigError, FMUError
from .slave import Slave, real_array, vr_array

TIMING_LOCALS = ("lateness", "round_trip")
"""Real locals of a HIL slave, read after every step (s)."""
COUNTERS = ("missed_deadlines", "lost_packets", "late_packets")
"""Integer locals of a HIL slave, read at the end."""
EMULATOR_START_TIMEOUT = 30.0
"""s to wait for a started emulator to say it listens."""


@dataclass(frozen=True)
class HILOptions:
    """How the run drives the device (the ``--hil-*`` options).

    Attributes
    ----------
    backend : str
        ``emulator`` or ``quanser``.
    address : str
        Device address; for the emulator, empty means "start one for this run".
    watchdog_timeout : float
        s; also the started emulator's watchdog.
    deadline_policy : str
        ``soft`` (count misses) or ``hard`` (stop at the first).
    emulator_preset : str
        Parameter set of a started emulator.
    """

    backend: str = "emulator"
    address: str = ""
    watchdog_timeout: float = 0.1
    deadline_policy: str = "soft"
    emulator_preset: str = "aero2_hifi"

    def plant_values(self, address: str) -> dict[str, Any]:
        """Start values of the HIL slave."""
        return {"backend": self.backend, "address": address,
                "watchdog_timeout": self.watchdog_timeout,
                "deadline_policy": self.deadline_policy}


def is_device(slave: Slave) -> bool:
    """Whether ``slave`` is a device in the loop (declares the HIL diagnostics)."""
    return all(name in slave.variables for name in (*TIMING_LOCALS, *COUNTERS))


def declares_device(path: Path) -> bool:
    """Whether the FMU at ``path`` is a device in the loop (read from its model description)."""
    from fmpy import read_model_description

    try:
        names = {v.name for v in read_model_description(str(path), validate=False).modelVariables}
    except Exception:  # noqa: BLE001 - an unreadable FMU is reported when it is loaded
        return False
    return all(name in names for name in (*TIMING_LOCALS, *COUNTERS))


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
                     "--parent-pid", str(os.getpid()), *extra_args]
        self.process: subprocess.Popen | None = None
        self.address = ""
        self.output: list[str] = []

    def __enter__(self) -> "EmulatorProcess":
        self.process = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True, start_new_session=True)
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


class TimingRecorder:
    """Observer: the HIL slave's lateness and round trip after every step."""

    def __init__(self, slave: Slave, steps: int) -> None:
        self.slave = slave
        self.vrs = vr_array([slave.variables[n].value_reference for n in TIMING_LOCALS])
        self.values = real_array([0.0] * len(TIMING_LOCALS))
        self.data = np.full((steps, len(TIMING_LOCALS)), np.nan)
        self.steps_done = 0

    def __call__(self, k: int, t: float) -> None:
        self.slave.get_reals(self.vrs, self.values)
        self.data[k] = self.values
        self.steps_done = k + 1

    def report(self, step: float) -> dict[str, Any]:
        """The HIL report: lateness and round-trip statistics and the slave's counters."""
        n = self.steps_done
        report: dict[str, Any] = {"steps": n, "step_s": step}
        for i, name in enumerate(TIMING_LOCALS):
            values = self.data[:n, i]
            values = values[np.isfinite(values)]
            report[name] = ({"median_s": float(np.median(values)),
                             "p99_s": float(np.percentile(values, 99)),
                             "max_s": float(values.max())} if len(values) else None)
        try:
            report.update(self.slave.get_values(list(COUNTERS)))
        except FMUError as exc:
            report["counters_error"] = str(exc)
        return report


def format_hil_report(report: dict[str, Any]) -> str:
    """The report as a few lines of text."""
    def stats(name: str) -> str:
        s = report.get(name)
        if not s:
            return f"{name}: n/a"
        return (f"{name}: median {s['median_s'] * 1e3:.3f} ms, p99 {s['p99_s'] * 1e3:.3f} ms, "
                f"max {s['max_s'] * 1e3:.3f} ms")
    counts = ", ".join(f"{name.replace('_', ' ')} {report.get(name, 'n/a')}" for name in COUNTERS)
    return (f"HIL report: {report['steps']} steps of {report['step_s'] * 1e3:g} ms\n"
            f"  {stats('lateness')}\n  {stats('round_trip')}\n  {counts}")


def write_hil_report(report: dict[str, Any], out_dir: Path) -> Path:
    """hil_report.json in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "hil_report.json"
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return path


def check_hil_options(options: HILOptions) -> None:
    """Raise :class:`ConfigError` naming the first bad ``--hil-*`` option."""
    if options.backend not in ("emulator", "quanser"):
        raise ConfigError(f"--hil-backend {options.backend!r}: choose emulator or quanser")
    if not options.watchdog_timeout > 0:
        raise ConfigError(f"--hil-watchdog {options.watchdog_timeout}: must be > 0 s")
    if options.deadline_policy not in ("soft", "hard"):
        raise ConfigError(f"--hil-deadline {options.deadline_policy!r}: choose soft or hard")
