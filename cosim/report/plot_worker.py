"""A run's plots drawn beside it, so that a user waits for the stepping and not for
matplotlib.

:class:`PlotWorker` forks a process before the run's FMUs are loaded. It imports matplotlib
(0.3 to 0.9 s, about as long as a 30 s run steps) while the run goes on the other core,
then waits. When the run ends, the parent hands it the plot points and the figures to draw
and goes on writing metrics.json; the worker forks once more (matplotlib already imported)
and the two processes draw half of the figures each, on both cores, while the parent waits.

Why fork and not spawn: a spawned process would import numpy, matplotlib and the project
afresh; a fork shares what is already imported. The fork happens before any FMU is
instantiated and before any thread starts, so the child holds no pythonfmu interpreter
state and no lock that another thread held. The worker ignores Ctrl-C and SIGTERM (the
parent decides when a run ends, and still draws an interrupted run's plots) and leaves
when its pipe closes, so it never outlives the command. Where it cannot be started or
dies, the parent draws the figures itself.
"""
from __future__ import annotations

import importlib
import multiprocessing
import os
import signal
from pathlib import Path

from .plot_points import PlotPoints

Job = tuple[str, Path]
"""(figure, PNG path): a key of :data:`cosim.report.plots.DRAWERS` and its file."""


def figures_of(points: PlotPoints, disturbed: bool, lyapunov: bool) -> list[str]:
    """The figures a run gets: tracking, errors and voltages always; sensing when the plant
    reports its true state, disturbances with a disturbance, and lyapunov when asked for
    and the controller reports its Lyapunov function."""
    figures = ["tracking", "errors", "voltages"]
    if points.has_truth:
        figures.append("sensing")
    if disturbed:
        figures.append("disturbances")
    if lyapunov and "lyapunov_V" in points.lines:
        figures.append("lyapunov")
    return figures


def draw_here(name: str, points: PlotPoints, jobs: list[Job]) -> list[Path]:
    """Draw ``jobs`` in this process."""
    from . import plots

    return [plots.draw(figure, name, points, path) for figure, path in jobs]


class PlotWorker:
    """The forked plotting process (the module docstring). Use :meth:`start`, then
    :meth:`submit` and :meth:`wait` once per run, and :meth:`close` (or ``with``)."""

    def __init__(self) -> None:
        context = multiprocessing.get_context("fork")
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, self._connection), daemon=True,
                                        name="cosim-plots")
        self._process.start()
        child.close()
        self._pending: tuple[str, PlotPoints, list[Job]] | None = None

    @classmethod
    def start(cls) -> PlotWorker | None:
        """A started worker, or None where processes cannot be forked (the plots are then
        drawn in this process)."""
        try:
            return cls()
        except (OSError, ValueError):
            return None

    def submit(self, name: str, points: PlotPoints, jobs: list[Job]) -> None:
        """Hand the worker the figures of the run ``name``; :meth:`wait` for them."""
        self._pending = (name, points, jobs)
        try:
            self._connection.send(self._pending)
        except (OSError, ValueError):  # the worker is gone: wait() draws them here
            self._connection.close()

    def wait(self) -> list[Path]:
        """The submitted figures' paths, once drawn.

        Raises
        ------
        RuntimeError
            If drawing failed (the worker's one-line reason).
        """
        name, points, jobs = self._pending
        self._pending = None
        try:
            status, said = self._connection.recv()
        except (EOFError, OSError, ValueError):  # the worker died: draw them here
            return draw_here(name, points, jobs)
        if status != "ok":
            raise RuntimeError(f"the plots of {name} could not be drawn: {said}")
        return said

    def close(self) -> None:
        """End the worker (it leaves when its pipe closes) and reap it."""
        self._connection.close()
        self._process.join()

    def __enter__(self) -> PlotWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _serve(connection, parent_end) -> None:
    parent_end.close()  # inherited by the fork: open here, it would hide the parent's close
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    importlib.import_module("cosim.report.plots")  # matplotlib, imported while the run steps

    while True:
        try:
            name, points, jobs = connection.recv()
        except EOFError:
            return
        try:
            connection.send(("ok", _draw_on_two_cores(name, points, jobs)))
        except Exception as exc:  # noqa: BLE001 - the parent reports it in one line
            connection.send(("error", _reason(exc)))


def _draw_on_two_cores(name: str, points: PlotPoints, jobs: list[Job]) -> list[Path]:
    """Draw every other job in a forked child and the rest here."""
    if len(jobs) < 2:
        return draw_here(name, points, jobs)
    read, write = os.pipe()
    child = os.fork()
    if child == 0:  # matplotlib is imported here already: the fork costs milliseconds
        os.close(read)
        said = b""
        try:
            draw_here(name, points, jobs[1::2])
        except Exception as exc:  # noqa: BLE001
            said = _reason(exc).encode("utf-8", "replace")
        os.write(write, said[:4000])
        os._exit(0)
    os.close(write)
    try:
        mine = draw_here(name, points, jobs[0::2])
    finally:
        with os.fdopen(read, "rb") as pipe:
            said = pipe.read().decode("utf-8", "replace")
        _, ended = os.waitpid(child, 0)
    if ended and not said:
        said = f"the second drawing process ended with wait status {ended}"
    if said:
        raise _SecondProcessFailed(said)
    theirs = [path for _, path in jobs[1::2]]
    return [path for pair in zip(mine, theirs) for path in pair] + mine[len(theirs):]


class _SecondProcessFailed(Exception):
    """The second drawing process's reason, passed on as it is."""


def _reason(exc: Exception) -> str:
    said = str(exc) if isinstance(exc, _SecondProcessFailed) else f"{type(exc).__name__}: {exc}"
    return " ".join(said.split())
