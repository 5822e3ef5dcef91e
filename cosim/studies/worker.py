"""What runs inside a study worker process: the FMUs arrive as bytes (no shared file system
needed), are extracted and instantiated once per worker process, and every run resets and reuses the
instances: FMPy users hit crashes after
about a thousand fresh instantiations, and instantiating costs more than a short run.

Everything that crosses the process boundary is plain data: :class:`FMUBlob`,
:class:`RunTask`, :class:`RunOutcome`, :class:`~cosim.master.system.SystemSpec`. A worker holds one
set of instances and runs one task at a time (a Dask worker with several threads gains
nothing from more: pythonfmu runs on the interpreter lock).
"""
from __future__ import annotations

import atexit
import hashlib
import math
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError, FMUError, ParameterError
from cosim.master.runner import simulate
from cosim.master.slave import FMUSlave
from cosim.master.system import System, SystemSpec
from cosim.report.metrics import METRIC_NAMES, RunMetrics, flatten
from cosim.scenarios.scenario import SIGNALS, Scenario

PARENT_POLL = 0.5
"""s between a pool worker's checks that the main process still lives."""


@dataclass(frozen=True)
class FMUBlob:
    """One component's FMU as bytes."""

    component: str
    data: bytes = field(repr=False)
    digest: str = ""

    @classmethod
    def read(cls, component: str, path: Path) -> "FMUBlob":
        """The FMU file of ``component``."""
        data = Path(path).read_bytes()
        return cls(component, data, hashlib.sha256(data).hexdigest())


@dataclass(frozen=True)
class RunTask:
    """One run: its id, the scenario with the run's values applied, its noise level, and
    the system it runs on: the index of its payload in the engine's (0 when it has one)."""

    run_id: int
    values: dict[str, Any]
    scenario: Scenario
    disturbance_std: tuple[float, float] | None
    algorithm: str
    system: int = 0


@dataclass
class RunOutcome:
    """What a run gives back: every metric of ``python -m cosim`` (flat names), or why not."""

    run_id: int
    values: dict[str, Any]
    status: str
    """``complete`` or ``failed``."""
    error: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    wall_time: float = 0.0
    """s in the worker for the whole run (reset, set-up, stepping, metrics)."""
    stepping_time: float = 0.0
    """s of the co-simulation loop alone."""
    worker: str = ""


class Workspace:
    """The extracted FMUs and their instances, wired as a system, for one worker process."""

    def __init__(self, spec: SystemSpec, blobs: tuple[FMUBlob, ...], scratch: Path | None) -> None:
        self.key = workspace_key(spec, blobs)
        self.folder = Path(tempfile.mkdtemp(prefix="cosim_worker_", dir=scratch))
        self.slaves: dict[str, FMUSlave] = {}
        try:
            for blob in blobs:
                path = self.folder / f"{blob.component}.fmu"
                path.write_bytes(blob.data)
                self.slaves[blob.component] = FMUSlave(path, blob.component)
            self.system = System(spec, self.slaves, list(SIGNALS))
        except Exception:
            self.close()
            raise
        self.runs = 0

    def reset(self) -> None:
        """Back to instantiated (raises FMUError if an instance cannot be reset)."""
        for slave in self.slaves.values():
            slave.reset()

    def run(self, task: RunTask) -> RunOutcome:
        self.runs += 1
        s = task.scenario
        metrics = RunMetrics(s.step, s.plant_parameters().V_max, s.metrics.settling_band,
                             s.metrics.steady_state_from)
        result = simulate(s, self.system, task.disturbance_std, task.algorithm,
                          sinks=[metrics], keep_columns=False)
        if not result.complete:
            return RunOutcome(task.run_id, task.values, "failed", result.error or "incomplete",
                              stepping_time=result.wall_time)
        return RunOutcome(task.run_id, task.values, "complete", metrics=flatten(metrics.result()),
                          stepping_time=result.wall_time)

    def close(self) -> None:
        for slave in self.slaves.values():
            slave.terminate()
        for slave in self.slaves.values():
            slave.free()
        self.slaves = {}
        shutil.rmtree(self.folder, ignore_errors=True)


def workspace_key(spec: SystemSpec, blobs: tuple[FMUBlob, ...]) -> tuple:
    """What identifies a workspace: the system and the FMUs' digests."""
    return (str(spec.source), tuple(b.digest for b in blobs))


# One workspace per process, and one run at a time in it: a Dask worker with several
# threads would otherwise run several pythonfmu instances on one interpreter lock for no
# gain. The lock makes extra threads wait instead.
_RUN_LOCK = threading.Lock()
_WORKSPACE: Workspace | None = None
_SCRATCH: Path | None = None


def _close_workspace() -> None:
    global _WORKSPACE
    workspace, _WORKSPACE = _WORKSPACE, None
    if workspace is not None:
        workspace.close()


atexit.register(_close_workspace)


def _workspace(spec: SystemSpec, blobs: tuple[FMUBlob, ...], fresh: bool = False) -> Workspace:
    global _WORKSPACE
    if _WORKSPACE is not None and _WORKSPACE.key == workspace_key(spec, blobs) and not fresh:
        if _WORKSPACE.runs:
            try:
                _WORKSPACE.reset()
            except FMUError:
                fresh = True  # an instance that cannot reset is rebuilt, once
        if not fresh:
            return _WORKSPACE
    _close_workspace()
    _WORKSPACE = Workspace(spec, blobs, _SCRATCH)
    return _WORKSPACE


def run_task(payload: tuple[SystemSpec, tuple[FMUBlob, ...]], task: RunTask) -> RunOutcome:
    """Run one task in this worker; never raises for a run's own failure (it is recorded)."""
    spec, blobs = payload
    start = time.perf_counter()
    with _RUN_LOCK:
        try:
            outcome = _workspace(spec, blobs).run(task)
        except (ConfigError, FMUError, ParameterError) as exc:
            # A run refused in set-up (a rejected parameter): the next run resets the
            # instances, which clears the fault; no re-instantiation.
            outcome = RunOutcome(task.run_id, task.values, "failed", str(exc))
        except Exception as exc:  # noqa: BLE001 - one broken run must not end the study
            _close_workspace()
            outcome = RunOutcome(task.run_id, task.values, "failed", f"{type(exc).__name__}: {exc}")
    outcome.wall_time = time.perf_counter() - start
    outcome.worker = f"{socket.gethostname()}:{os.getpid()}"
    if outcome.status == "complete":
        for name in METRIC_NAMES:
            outcome.metrics.setdefault(name, math.nan)
    return outcome


def run_task_of(payloads: tuple[tuple[SystemSpec, tuple[FMUBlob, ...]], ...],
                task: RunTask) -> RunOutcome:
    """:func:`run_task` on the system of ``task`` among ``payloads`` (one engine, several
    systems: a worker rebuilds its instances only when its next run is on another one)."""
    return run_task(payloads[task.system], task)


# --- the local pool's per-process payloads (sent once, by the pool initializer) ------------
_PAYLOADS: tuple[tuple[SystemSpec, tuple[FMUBlob, ...]], ...] = ()


def init_pool_worker(payloads: tuple[tuple[SystemSpec, tuple[FMUBlob, ...]], ...], scratch: str,
                     parent: int) -> None:
    """ProcessPoolExecutor initializer: keep the FMUs of every system for this process's
    runs, extract them under the pool's ``scratch`` folder, leave Ctrl-C to the main
    process, and exit when the main process is gone."""
    global _PAYLOADS, _SCRATCH
    _PAYLOADS = payloads
    _SCRATCH = Path(scratch)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    # Registered last, so run first at exit: free the FMUs, then leave without the
    # interpreter's teardown, which pythonfmu's libraries race ("corrupted double-linked
    # list" at a spawned worker's exit, seen once in seven compares), as the main process
    # does (cosim.cli.console_main). Its results went back before the pool shut it down.
    atexit.register(_leave_pool_worker)


def _leave_pool_worker() -> None:
    _close_workspace()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(0)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL)
    _close_workspace()
    os._exit(1)


def run_pool_task(task: RunTask) -> RunOutcome:
    """A task in a local pool worker (the FMUs came with :func:`init_pool_worker`)."""
    return run_task_of(_PAYLOADS, task)
