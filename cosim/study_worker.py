"""What runs inside a study worker process: the FMUs arrive as bytes (no shared file system
needed), are extracted and instantiated once per worker (per thread, for Dask workers with
several threads), and every run resets and reuses the instances: FMPy users hit crashes after
about a thousand fresh instantiations, and instantiating costs more than a short run.

Everything that crosses the process boundary is plain data: :class:`FMUBlob`,
:class:`RunTask`, :class:`RunOutcome`, :class:`~cosim.system.SystemSpec`.
"""
from __future__ import annotations

import atexit
import hashlib
import math
import os
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .exceptions import ConfigError, FMUError, ParameterError
from .metrics import METRIC_NAMES, flatten, run_metrics
from .runner import simulate
from .scenario import SIGNALS, Scenario
from .slave import FMUSlave
from .system import System, SystemSpec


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
    """One run: its id, the scenario with the run's values applied, its noise level."""

    run_id: int
    values: dict[str, Any]
    scenario: Scenario
    disturbance_std: tuple[float, float] | None
    algorithm: str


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
    """The extracted FMUs and their instances, wired as a system, for one worker thread."""

    def __init__(self, spec: SystemSpec, blobs: tuple[FMUBlob, ...]) -> None:
        self.key = (spec.source, tuple(b.digest for b in blobs))
        self.folder = Path(tempfile.mkdtemp(prefix="cosim_worker_"))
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

    def run(self, task: RunTask) -> RunOutcome:
        if self.runs:
            for slave in self.slaves.values():
                slave.reset()
        self.runs += 1
        result = simulate(task.scenario, self.system, task.disturbance_std, task.algorithm)
        s = task.scenario
        if not result.complete:
            return RunOutcome(task.run_id, task.values, "failed", result.error or "incomplete",
                              stepping_time=result.wall_time)
        metrics = flatten(run_metrics(result.columns, s.step, result.v_max,
                                      s.metrics.settling_band, s.metrics.steady_state_from))
        return RunOutcome(task.run_id, task.values, "complete", metrics=metrics,
                          stepping_time=result.wall_time)

    def close(self) -> None:
        for slave in self.slaves.values():
            slave.terminate()
        for slave in self.slaves.values():
            slave.free()
        self.slaves = {}
        shutil.rmtree(self.folder, ignore_errors=True)


_LOCAL = threading.local()
_ALL: list[Workspace] = []
_ALL_LOCK = threading.Lock()


def _close_all() -> None:
    with _ALL_LOCK:
        for workspace in _ALL:
            workspace.close()
        _ALL.clear()


atexit.register(_close_all)


def _workspace(spec: SystemSpec, blobs: tuple[FMUBlob, ...]) -> Workspace:
    current = getattr(_LOCAL, "workspace", None)
    key = (spec.source, tuple(b.digest for b in blobs))
    if current is not None and current.key == key:
        return current
    if current is not None:
        current.close()
    workspace = Workspace(spec, blobs)
    _LOCAL.workspace = workspace
    with _ALL_LOCK:
        _ALL.append(workspace)
    return workspace


def _discard_workspace() -> None:
    workspace = getattr(_LOCAL, "workspace", None)
    _LOCAL.workspace = None
    if workspace is not None:
        workspace.close()
        with _ALL_LOCK:
            if workspace in _ALL:
                _ALL.remove(workspace)


def run_task(payload: tuple[SystemSpec, tuple[FMUBlob, ...]], task: RunTask) -> RunOutcome:
    """Run one task in this worker; never raises for a run's own failure (it is recorded)."""
    spec, blobs = payload
    start = time.perf_counter()
    worker = f"{os.getpid()}"
    try:
        outcome = _workspace(spec, blobs).run(task)
    except (ConfigError, FMUError, ParameterError) as exc:
        # The instances may be in any state after a failed set-up: start the next run afresh.
        _discard_workspace()
        outcome = RunOutcome(task.run_id, task.values, "failed", str(exc))
    except Exception as exc:  # noqa: BLE001 - one broken run must not end the study
        _discard_workspace()
        outcome = RunOutcome(task.run_id, task.values, "failed", f"{type(exc).__name__}: {exc}")
    outcome.wall_time = time.perf_counter() - start
    outcome.worker = worker
    if outcome.status == "complete":
        for name in METRIC_NAMES:
            outcome.metrics.setdefault(name, math.nan)
    return outcome


# --- the local pool's per-process payload (sent once, by the pool initializer) -------------
_PAYLOAD: tuple[SystemSpec, tuple[FMUBlob, ...]] | None = None


def init_pool_worker(payload: tuple[SystemSpec, tuple[FMUBlob, ...]]) -> None:
    """ProcessPoolExecutor initializer: keep the FMUs for this process's runs."""
    global _PAYLOAD
    _PAYLOAD = payload


def run_pool_task(task: RunTask) -> RunOutcome:
    """A task in a local pool worker (the FMUs came with :func:`init_pool_worker`)."""
    return run_task(_PAYLOAD, task)
