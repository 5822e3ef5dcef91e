"""Recording a run as it goes: the step loop fills a chunk of frame rows, the
:class:`Recorder` names their columns and hands each chunk to its sinks, which write,
summarise or keep it. Nothing here grows with the run's length except a
:class:`ColumnStore`, which keeps every step for callers that ask for the columns.

A sink's call sequence: ``start(layout)`` once, after the slaves are initialised and
before the first step; ``add(chunk)`` for each chunk of steps in order (a dict of named
1-D arrays, ``time`` first, the sink's to keep); ``close(status)`` once after the last
step, with ``complete`` or ``incomplete: <why>`` (also after a fault or an interrupt, with
every step before it added).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from fmu_src.noise import scale_from_statistics

from .native.loop import CHUNK
from .system import System


DEVICE_CHUNK = 10
"""Steps per chunk with a device in the loop. A chunk's sinks run between two steps of a
real-time loop (about 17 us per step to format, write and sum here, so 0.2 ms per chunk
of 10): their time must fit in the period's slack, not make the next step late."""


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
    calls :meth:`commit` for each chunk, which goes to the sinks. :attr:`sink_seconds` is
    the time the sinks took (a run's stepping time leaves it out).
    """

    def __init__(self, system: System, steps: int, t0: float, h: float,
                 sinks: list[Sink], switching: dict[str, float] | None = None,
                 device_timing: Any = None, chunk: int = CHUNK) -> None:
        self.t0, self.h = t0, h
        self.sinks = list(sinks)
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
                        dict(switching or {}), device_timing)
        for sink in self.sinks:  # before the run: not part of the sinks' time while it steps
            sink.start(layout)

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
        self.steps_done = end
        self._timed(lambda sink: sink.add(chunk))

    def close(self, status: str) -> None:
        """Tell every sink the run is over, and how it ended; each is told even if one
        before it fails (its error is raised after)."""
        errors = []

        def close_one(sink: Sink) -> None:
            try:
                sink.close(status)
            except OSError as exc:
                errors.append(exc)
        self._timed(close_one)
        if errors:
            raise errors[0]

    def _timed(self, call) -> None:
        start = time.perf_counter()
        try:
            for sink in self.sinks:
                call(sink)
        finally:
            self.sink_seconds += time.perf_counter() - start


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
