"""Where study runs execute: a local pool of spawned processes (default, one per core) or a
Dask distributed cluster. Both take the same tasks and yield outcomes as runs finish.

Threads are no use: pythonfmu FMUs share one interpreter and its lock, so the parallelism
is processes (the local pool), or Dask workers started with one thread each.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from cosim.exceptions import ConfigError, StudyInterrupted
from cosim.master.system import SystemSpec

from .worker import FMUBlob, RunOutcome, RunTask, init_pool_worker, run_pool_task, run_task_of

Payload = tuple[SystemSpec, tuple[FMUBlob, ...]]


class Engine(ABC):
    """Runs tasks in parallel; :meth:`run` yields each outcome as soon as it is known."""

    workers: int

    @abstractmethod
    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        """Outcomes in completion order; a run that kills its worker comes back failed."""

    def map(self, tasks: list[RunTask]) -> list[RunOutcome]:
        """Outcomes in the order of ``tasks``."""
        by_id = {o.run_id: o for o in self.run(tasks)}
        return [by_id[t.run_id] for t in tasks]

    def close(self, abort: bool = False) -> None:
        """Release the workers (``abort``: at once, dropping runs in flight)."""

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, exc_type, *exc_info) -> None:
        self.close(abort=exc_type is not None and issubclass(exc_type, KeyboardInterrupt))


@contextlib.contextmanager
def _ctrl_c_held():
    """SIGINT blocked in this thread while pool workers are started in it. A process keeps
    its parent's signal mask through exec, so a worker begins deaf to Ctrl-C: a Ctrl-C to
    the process group in a spawned worker's first second (its imports, before its
    initializer ignores SIGINT) printed a worker's traceback. The main process's own
    Ctrl-C is only held: delivered when the block ends."""
    try:
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, OSError, ValueError):  # no POSIX signal masks here
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


WORKER_DIED = ("the worker process died during this run (a crash in an FMU?); rerun it "
               "alone to see its output")


class LocalPool(Engine):
    """``workers`` spawned processes; the FMUs of every system in ``payloads`` are sent to
    each once, at its start (one pool for a whole command: a pool's start, spawning and
    importing, costs more than a short run).

    A run that kills its worker (a segfault in an FMU) breaks the pool: the pool is
    rebuilt, the runs that were in flight are run again one at a time to find the one that
    kills, and that one is recorded as failed; the study goes on.
    """

    def __init__(self, payloads: tuple[Payload, ...], workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"--workers {self.workers}: must be >= 1")
        self.payloads = payloads
        self.scratch = tempfile.mkdtemp(prefix="cosim_pool_")
        self.pool = self._start()

    def _start(self) -> ProcessPoolExecutor:
        with _ctrl_c_held():  # its resource tracker may start here
            return ProcessPoolExecutor(self.workers,
                                       mp_context=multiprocessing.get_context("spawn"),
                                       initializer=init_pool_worker,
                                       initargs=(self.payloads, self.scratch, os.getpid()))

    def _submit(self, task: RunTask):
        with _ctrl_c_held():  # the executor starts its workers in submit
            return self.pool.submit(run_pool_task, task)

    def _restart(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = self._start()

    def _alone(self, task: RunTask) -> RunOutcome:
        try:
            return self._submit(task).result()
        except BrokenProcessPool:
            self._restart()
            return RunOutcome(task.run_id, task.values, "failed", WORKER_DIED)

    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        # Keep a bounded number in flight, so that an interruption leaves little queued work
        # and results stream back in about id order.
        queue = iter(tasks)
        pending: dict = {}
        held: list[RunTask] = []  # not yet submitted: the pool had died under the submit
        try:
            while True:
                while len(pending) < 2 * self.workers:
                    task = held.pop() if held else next(queue, None)
                    if task is None:
                        break
                    try:
                        pending[self._submit(task)] = task
                    except BrokenProcessPool:
                        held.append(task)
                        if not pending:  # nothing in flight to find the culprit among
                            self._restart()
                            continue
                        break
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                suspects = []
                for future in done:
                    task = pending.pop(future)
                    try:
                        yield future.result()
                    except BrokenProcessPool:
                        suspects.append(task)
                if suspects:
                    suspects += list(pending.values())  # every run the dead pool held
                    pending.clear()
                    self._restart()
                    for task in sorted(suspects, key=lambda t: t.run_id):
                        yield self._alone(task)
        finally:
            for future in pending:
                future.cancel()

    def close(self, abort: bool = False) -> None:
        if abort:
            # After Ctrl-C the executor's own shutdown can wait forever on a queue the
            # interrupt broke: end our worker processes by their ids, then let it go.
            for process in list(getattr(self.pool, "_processes", {}).values()):
                if process.is_alive():
                    process.terminate()
            self.pool.shutdown(wait=False, cancel_futures=True)
        else:
            self.pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(self.scratch, ignore_errors=True)


def scheduler_address(address: str | None) -> str:
    """The scheduler ``--dask`` names (None: the configured one, ``"local"``: a LocalCluster),
    checked before a study writes anything: dask[distributed] installed, an address
    configured, and, for a TCP address, something listening there.

    Raises
    ------
    ConfigError
        In one line, for each of those.
    """
    try:
        import dask
        import dask.distributed  # noqa: F401 - what the engine needs
    except ImportError:
        raise ConfigError("--dask needs dask[distributed]: pip install 'ipbsmc-aero2[dask]'") from None
    if address is None:
        address = dask.config.get("scheduler-address", None)
        if not address:
            raise ConfigError("--dask: no scheduler configured (set DASK_SCHEDULER_ADDRESS "
                              "or scheduler-address, give an address, or use --dask local)")
    if address != "local":
        host, _, port = address.removeprefix("tcp://").rpartition(":")
        try:
            socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), 5.0).close()
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--dask {address}: cannot connect: {exc}") from None
    return address


class DaskEngine(Engine):
    """A Dask distributed cluster: ``address`` of a scheduler, ``"local"`` for a
    ``LocalCluster`` of ``workers`` single-threaded processes, or None for the standard Dask
    configuration (``DASK_SCHEDULER_ADDRESS`` / ``scheduler-address``).

    The FMUs are scattered to every worker once; the workers need this project installed.
    """

    def __init__(self, payloads: tuple[Payload, ...], address: str | None,
                 workers: int | None = None) -> None:
        address = scheduler_address(address)
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        try:
            if address == "local":
                self.cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                            threads_per_worker=1, processes=True,
                                            dashboard_address=None, host="127.0.0.1")
                self.client = Client(self.cluster)
            else:
                self.client = Client(address, timeout="10s")
        except (OSError, ValueError, TimeoutError) as exc:
            self.close()
            raise ConfigError(f"--dask {address}: cannot connect: {exc}") from None
        info = self.client.scheduler_info().get("workers", {})
        self.workers = max(1, len(info))
        threads = {w.get("nthreads", 1) for w in info.values()}
        if max(threads, default=1) > 1:
            print(f"warning: Dask workers have {max(threads)} threads: runs in one worker "
                  f"process take turns (start workers with --nthreads 1 and more processes)",
                  file=sys.stderr)
        self.payloads = self.client.scatter(payloads, broadcast=True)

    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        by_key = {}
        for task in tasks:
            future = self.client.submit(run_task_of, self.payloads, task, pure=False)
            by_key[future.key] = (future, task)
        try:
            yield from self._completed(by_key)
        except (OSError, TimeoutError) as exc:  # the scheduler went away
            raise StudyInterrupted(f"lost the Dask cluster: {type(exc).__name__}: {exc}") from None
        finally:
            self.client.cancel([f for f, _ in by_key.values() if not f.done()])

    def _completed(self, by_key: dict) -> Iterator[RunOutcome]:
        from dask.distributed import as_completed

        for future in as_completed([f for f, _ in by_key.values()]):
            task = by_key[future.key][1]
            try:
                outcome = future.result()
            except (OSError, TimeoutError):
                raise
            except Exception as exc:  # noqa: BLE001 - KilledWorker after Dask's retries
                # The run took its worker down every time Dask retried it: record it.
                outcome = RunOutcome(task.run_id, task.values, "failed",
                                     f"{WORKER_DIED} ({type(exc).__name__}: {exc})")
            yield outcome

    def close(self, abort: bool = False) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_engine(payload: Payload, workers: int | None, dask: str | None | bool,
                more: Sequence[Payload] = ()) -> Engine:
    """The local pool, or a Dask engine when ``dask`` is set (True: the configured one), for
    the system of ``payload`` and those of ``more``: a task's ``system`` is the index of its
    own in (``payload``, *``more``)."""
    payloads = (payload, *more)
    if dask is False or dask is None:
        return LocalPool(payloads, workers)
    return DaskEngine(payloads, None if dask is True else dask, workers)
