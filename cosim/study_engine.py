"""Where study runs execute: a local pool of spawned processes (default, one per core) or a
Dask distributed cluster. Both take the same tasks and yield outcomes as runs finish.

Threads are no use: pythonfmu FMUs share one interpreter and its lock, so the parallelism
is processes (the local pool), or Dask workers started with one thread each.
"""
from __future__ import annotations

import multiprocessing
import os
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from .exceptions import ConfigError, StudyInterrupted
from .study_worker import FMUBlob, RunOutcome, RunTask, init_pool_worker, run_pool_task, run_task
from .system import SystemSpec

Payload = tuple[SystemSpec, tuple[FMUBlob, ...]]


class Engine(ABC):
    """Runs tasks in parallel; :meth:`run` yields each outcome as soon as it is known."""

    workers: int

    @abstractmethod
    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        """Outcomes in completion order. Raises :class:`StudyInterrupted` when the engine
        itself fails (a worker process died); outcomes yielded before stay valid."""

    def map(self, tasks: list[RunTask]) -> list[RunOutcome]:
        """Outcomes in the order of ``tasks``."""
        by_id = {o.run_id: o for o in self.run(tasks)}
        return [by_id[t.run_id] for t in tasks]

    def close(self) -> None:
        """Release the workers."""

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


class LocalPool(Engine):
    """``workers`` spawned processes; the FMUs are sent to each once, at its start."""

    def __init__(self, payload: Payload, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise ConfigError(f"--workers {self.workers}: must be >= 1")
        self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=init_pool_worker, initargs=(payload,))

    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        # Keep a bounded number in flight, so that an interruption leaves little queued work
        # and results stream back in about id order.
        queue = iter(tasks)
        pending = set()
        try:
            while True:
                while len(pending) < 2 * self.workers:
                    task = next(queue, None)
                    if task is None:
                        break
                    pending.add(self.pool.submit(run_pool_task, task))
                if not pending:
                    return
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
        except BrokenProcessPool as exc:
            raise StudyInterrupted(f"a worker process died ({exc}); the runs in flight are "
                                   f"lost") from None
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskEngine(Engine):
    """A Dask distributed cluster: ``address`` of a scheduler, ``"local"`` for a
    ``LocalCluster`` of ``workers`` single-threaded processes, or None for the standard Dask
    configuration (``DASK_SCHEDULER_ADDRESS`` / ``scheduler-address``).

    The FMUs are scattered to every worker once; the workers need this project installed.
    """

    def __init__(self, payload: Payload, address: str | None, workers: int | None = None) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--dask needs dask[distributed]: pip install 'ipbsmc-aero2[dask]'") from None
        self.cluster = None
        try:
            if address == "local":
                self.cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                            threads_per_worker=1, processes=True,
                                            dashboard_address=None, host="127.0.0.1")
                self.client = Client(self.cluster)
            else:
                self.client = Client(address) if address else Client()
        except (OSError, ValueError, TimeoutError) as exc:
            self.close()
            raise ConfigError(f"--dask {address or '(configured scheduler)'}: cannot connect: {exc}") from None
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        self.payload = self.client.scatter(payload, broadcast=True)

    def run(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        from dask.distributed import as_completed

        futures = [self.client.submit(run_task, self.payload, task, pure=False) for task in tasks]
        try:
            for future in as_completed(futures):
                try:
                    yield future.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after retries
                    raise StudyInterrupted(f"Dask task failed: {type(exc).__name__}: {exc}") from None
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_engine(payload: Payload, workers: int | None, dask: str | None | bool) -> Engine:
    """The local pool, or a Dask engine when ``dask`` is set (True: the configured one)."""
    if dask is False or dask is None:
        return LocalPool(payload, workers)
    return DaskEngine(payload, None if dask is True else dask, workers)
