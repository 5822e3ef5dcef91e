"""Recording a run as it goes: the step loop fills a chunk of frame rows, the
:class:`Recorder` names their columns and hands each chunk to its sinks, which write,
summarise or keep it. Nothing here grows with the run's length except a
:class:`ColumnStore`, which keeps every step for callers that ask for the columns.

A sink's call sequence: ``start(layout)`` once, after the slaves are initialised and
before the first step; ``add(chunk)`` for each chunk of steps in order (a dict of named
1-D arrays, ``time`` first, the sink's to keep); ``close(status)`` once after the last
step, with ``complete`` or ``incomplete: <why>`` (also after a fault, an interrupt or a
sink's own error, with every step before it added).

With a device in the loop the sinks run on a thread of their own (:class:`JobThread`), in
order, so that formatting, summing and writing never delay a step of the real-time loop:
the loop's thread only copies each chunk out of its buffer. A sink that must run on the
loop's thread (it makes FMI calls) says so with ``on_loop_thread = True``.
"""
from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from cosim.exceptions import NonFiniteValue
from fmu_src.noise import scale_from_statistics

from .native.loop import CHUNK
from .system import System


DEVICE_CHUNK = 10
"""Steps per chunk with a device in the loop: the loop's thread copies each chunk out of
its buffer and queues it for the sinks' thread, a few microseconds between two steps."""
DEVICE_SWITCH_INTERVAL = 1e-4
"""s: the interpreter's switch interval during a device run (``sys.setswitchinterval``;
5 ms by default). When the loop's thread wakes for its deadline while the sinks' thread
holds the GIL, it waits at most this long, well inside the pacing's 0.2 ms spin margin
(:mod:`fmu_src.device.pacing`)."""


@dataclass(frozen=True)
class Layout:
    """What a sink learns before the first step."""

    names: list[str]
    """Column names, ``time`` first."""
    units: dict[str, str | None]
    steps: int
    """Steps the run is to take (fewer are added when it stops early)."""
    t0: float
    h: float
    """Communication step, s."""
    switching: dict[str, float] = field(default_factory=dict)
    """The controller's gamma_theta, gamma_psi (N*m) and phi (rad/s), those it has."""
    device_timing: Any = None
    """The :class:`~cosim.master.observers.TimingRecorder` of a device in the loop, or None."""
    jobs: JobThread | None = None
    """The thread the sinks run on (a device in the loop), for a sink on the loop's thread
    to hand its own writing to, after the chunks already queued; None: no such thread."""


class JobThread:
    """Run the callables it is given, in order, on a thread of its own. The first exception
    a job raises stops the jobs after it (a sink that failed gets nothing more) and is
    raised by the next :meth:`submit`, :meth:`check` or :meth:`close`."""

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            if self._error is None:
                try:
                    job()
                except BaseException as exc:  # noqa: BLE001 - kept for the caller to raise
                    self._error = exc

    def submit(self, job: Callable[[], None]) -> None:
        """Queue ``job``; raises the error of an earlier one."""
        self.check()
        self._jobs.put(job)

    def check(self) -> None:
        """Raise the first error a job raised, if any."""
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Wait for every queued job, end the thread, then raise the first error, if any."""
        self._jobs.put(None)
        self._thread.join()
        self.check()


class Sink(Protocol):
    """Gets a run's steps chunk by chunk (call sequence in the module docstring)."""

    def start(self, layout: Layout) -> None: ...

    def add(self, chunk: dict[str, np.ndarray]) -> None: ...

    def close(self, status: str) -> None: ...


class Recorder:
    """Record, at every step k, what each slave used and produced in that step.

    Columns: every input of every slave (the value it was given for [t_k, t_k + h]), and
    every output that is not connected to anything. A sampled-data slave's output (a
    controller's s, e) is read after its step k, which computed it from the inputs at t_k;
    the plant's outputs after its step k are its state at t_{k+1}, so its unconnected ones
    (the true state) are recorded as they were before step k, at t_k, like the measurements
    its connected outputs fed into row k (row 0: the values after initialisation). Connected
    outputs are not repeated: their value is the input they feed. A column is named after
    its variable, or ``Component.variable`` where two slaves share the name.

    Pass the recorder as the algorithm's ``record``: the loop fills :attr:`buffer` and
    calls :meth:`commit` for each chunk, which goes to the sinks; :meth:`close` ends them
    (also when a sink fails to start: those started are closed before the error is raised).
    :attr:`sink_seconds` is the time the sinks took on the loop's thread (a run's stepping
    time leaves it out); ``background`` runs them on a :class:`JobThread`.
    """

    def __init__(self, system: System, steps: int, t0: float, h: float,
                 sinks: list[Sink], switching: dict[str, float] | None = None,
                 device_timing: Any = None, chunk: int = CHUNK, background: bool = False) -> None:
        self.t0, self.h = t0, h
        self.sinks = list(sinks)
        self._inline = [s for s in self.sinks if getattr(s, "on_loop_thread", False)]
        self._queued = [s for s in self.sinks if s not in self._inline]
        self._jobs = JobThread("recording sinks") if background else None
        connected = {(c.source, c.source_var) for c in system.spec.connections}
        entries = []  # (component, variable, unit, index in the port's inputs + outputs)
        port_offsets = {}  # where each port's inputs start in the system's frame
        offset = 0
        for port in system.ordered_ports():
            variables = port.slave.variables
            port_offsets[port.name] = offset
            offset += len(port.input_names) + len(port.output_names)
            entries += [(port.name, n, variables[n].unit, i) for i, n in enumerate(port.input_names)]
            entries += [(port.name, n, variables[n].unit, len(port.input_names) + i)
                        for i, n in enumerate(port.output_names) if (port.name, n) not in connected]
        # The frame holds every port's buffers in this order: one row copy records a step.
        self.buffer = np.zeros((chunk, system.frame_size))
        counts: dict[str, int] = {}
        for _, name, _, _ in entries:
            counts[name] = counts.get(name, 0) + 1
        self.columns: dict[str, int] = {}
        self.units: dict[str, str | None] = {"time": "s"}
        for comp, name, unit, local in entries:
            label = name if counts[name] == 1 else f"{comp}.{name}"
            self.columns[label] = port_offsets[comp] + local
            self.units[label] = unit
        self.steps_done = 0
        self.sink_seconds = 0.0
        plant = system.ports[system.spec.plant]
        plant_outputs = {port_offsets[plant.name] + len(plant.input_names) + i
                         for i in range(len(plant.output_names))}
        self._at_step_start = {index for index in self.columns.values() if index in plant_outputs}
        frame = np.frombuffer(system.frame, dtype=np.float64, count=system.frame_size)
        self._carry = frame.copy()  # the frame before the next step: after initialisation
        layout = Layout(["time", *self.columns], self.units, steps, t0, h,
                        dict(switching or {}), device_timing, self._jobs)
        started = []
        try:
            for sink in self.sinks:  # before the run: not part of the sinks' time while it steps
                sink.start(layout)
                started.append(sink)
        except BaseException as exc:
            self.sinks, self._inline = started, [s for s in self._inline if s in started]
            self._queued = [s for s in self._queued if s in started]
            self.abort(f"incomplete: the recording could not start: {exc}")
            raise

    def commit(self, begin: int, end: int) -> None:
        """Rows 0 .. end-begin-1 of :attr:`buffer` hold steps begin .. end-1: name them and
        hand them to the sinks."""
        rows = self.buffer[:end - begin]
        chunk = {"time": self.t0 + np.arange(begin, end) * self.h}
        for label, index in self.columns.items():
            if index in self._at_step_start:
                chunk[label] = np.concatenate(([self._carry[index]], rows[:-1, index]))
            else:
                chunk[label] = rows[:, index].copy()
        self._carry = rows[-1].copy()
        diverged = _first_non_finite(chunk)
        if diverged is not None:  # hand the sinks the rows to that step, then end the run
            index, label = diverged
            value = chunk[label][index]
            chunk = {name: values[:index + 1] for name, values in chunk.items()}
            end = begin + index + 1
        start = time.perf_counter()
        try:
            # The queued sinks first: what an inline sink hands to the thread (the HIL
            # report's refresh) then comes after the rows it counts.
            if self._jobs is not None:
                self._jobs.submit(lambda: [sink.add(chunk) for sink in self._queued])
            else:
                for sink in self._queued:
                    sink.add(chunk)
            for sink in self._inline:
                sink.add(chunk)
        finally:
            self.sink_seconds += time.perf_counter() - start
        self.steps_done = end  # only once every sink has it (or has it queued)
        if diverged is not None:
            raise NonFiniteValue(f"{label} = {value} at t = {chunk['time'][-1]:.6g} s (step "
                                 f"{end - 1}): the run diverged or a value overflowed")

    def close(self, status: str) -> None:
        """Tell every sink the run is over, and how it ended; each is told even if one
        before it fails, and the first error is raised after."""
        errors: list[BaseException] = []

        def close_all(sinks: list[Sink], how: str) -> None:
            for sink in sinks:
                try:
                    sink.close(how)
                except Exception as exc:  # noqa: BLE001 - raised after the others are closed
                    errors.append(exc)

        start = time.perf_counter()
        try:
            if self._jobs is not None:
                jobs, self._jobs = self._jobs, None
                try:
                    jobs.submit(lambda: close_all(self._queued, status))
                except Exception:  # noqa: BLE001 - a sink failed on the thread: raised below
                    pass
                try:
                    jobs.close()
                except Exception as exc:  # noqa: BLE001
                    # A sink failed on the thread, and every job after it was skipped (its
                    # chunks, the closing): the run may have ended as if all was well, but
                    # the sinks must not say so.
                    errors.append(exc)
                    close_all(self._queued, f"incomplete: the results could not be written: {exc}")
            else:
                close_all(self._queued, status)
            close_all(self._inline, status)
        finally:
            self.sink_seconds += time.perf_counter() - start
        self.sinks = self._inline = self._queued = []
        if errors:
            raise errors[0]

    def abort(self, status: str) -> None:
        """:meth:`close`, with any error of the sinks dropped: for a run that is already
        failing with an error of its own."""
        try:
            self.close(status)
        except Exception:  # noqa: BLE001 - the run's own error is the one reported
            pass


def _first_non_finite(chunk: dict[str, np.ndarray]) -> tuple[int, str] | None:
    """(row, column) of the earliest inf or NaN in ``chunk``, or None: one vectorised check
    per column and chunk."""
    found = None
    for label, values in chunk.items():
        if not np.isfinite(values).all():
            index = int(np.argmin(np.isfinite(values)))
            if found is None or index < found[0]:
                found = (index, label)
    return found


class ColumnStore:
    """Sink: every step in memory, for :attr:`columns` after the run (short runs, tests,
    overlays; a long run on the command line streams to disk instead)."""

    def __init__(self) -> None:
        self._chunks: list[dict[str, np.ndarray]] = []
        self._names: list[str] = []

    def start(self, layout: Layout) -> None:
        self._names = list(layout.names)

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        self._chunks.append(chunk)

    def close(self, status: str) -> None:
        pass

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """The recorded steps as named columns (``time`` first)."""
        return {name: np.concatenate([c[name] for c in self._chunks]) if self._chunks
                else np.zeros(0) for name in self._names}


class VoltageScale:
    """Sink: the statistics of Vp and Vy that scale a disturbance
    (:func:`fmu_src.noise.scale_from_statistics`), summed as the run goes."""

    VOLTAGES = ("Vp", "Vy")

    def __init__(self) -> None:
        self._sum_squares = [0.0, 0.0]
        self._peak = [0.0, 0.0]
        self._count = 0

    def start(self, layout: Layout) -> None:
        pass

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        for i, name in enumerate(self.VOLTAGES):
            v = chunk[name]
            self._sum_squares[i] += float(np.dot(v, v))
            self._peak[i] = max(self._peak[i], float(np.max(np.abs(v))))
        self._count += len(chunk["time"])

    def close(self, status: str) -> None:
        pass

    def scale(self, relative_to: str) -> tuple[float, float]:
        """(Vp, Vy) noise std for a disturbance scale of 1 (V)."""
        n = max(self._count, 1)
        return tuple(scale_from_statistics(self._sum_squares[i] / n, self._peak[i], relative_to)
                     for i in range(2))
