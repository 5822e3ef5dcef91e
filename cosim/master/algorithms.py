"""Fixed-step master algorithms: Gauss-Seidel and Jacobi.

Both run at t_k = t0 + k*h (never accumulated). In each step every slave gets its inputs
copied from its sources' output buffers and from the scenario's signal row k, steps, and its
outputs are read back into its buffer.

- Gauss-Seidel steps the slaves in the system's order; a slave sees the outputs its
  predecessors produced in this same step (the controller samples y(t_k), the plant then
  receives u_k: no delay, as on a real-time target).
- Jacobi sets every slave's inputs from the outputs of the previous step, then steps them all:
  each connection adds one step of delay (what libcosim and fmpy.ssp do).

Each runs in one of two loops with the same result, bit for bit: the C loop of
:mod:`cosim.master.native.loop` (``loop="native"``; ``"auto"`` takes it where it can be built) or
the Python loop below (``loop="python"``). Both go through the run in chunks of
:data:`~cosim.master.native.loop.CHUNK` steps, so nothing grows with the run's length: a
chunk's signal rows are asked for when it starts, the loop copies the system's frame (every
port's buffers) after each step into the next row of the record's chunk buffer, and hands
the filled rows to ``record.commit`` when the chunk ends or a step fails. It calls
``observe(k, t_k)`` after every step (Python) or after every chunk (native).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, Protocol, Sequence

import numpy as np

from cosim.exceptions import ConfigError
from cosim.master.native.loop import CHUNK, LOOPS, NativeLoop

from .system import Port, System

StepObserver = Callable[[int, float], None]
SignalRows = Callable[[int, int], np.ndarray]
"""``rows(begin, end)``: the scenario's signals of steps begin .. end-1, one row per step."""


class ChunkRecord(Protocol):
    """Where a loop records the frame after each step (:class:`cosim.master.recording.Recorder`)."""

    buffer: np.ndarray
    """chunk x ``system.frame_size``, C-contiguous float64: row i gets step begin + i."""

    def commit(self, begin: int, end: int) -> None:
        """Rows 0 .. end-begin-1 of :attr:`buffer` now hold steps begin .. end-1."""


class Algorithm(ABC):
    """Advance a system over ``steps`` communication steps.

    Parameters
    ----------
    loop : str
        ``auto``, ``native`` or ``python`` (:data:`cosim.master.native.loop.LOOPS`).
    """

    name: str
    jacobi: bool

    def __init__(self, loop: str = "auto") -> None:
        if loop not in LOOPS:
            raise ConfigError(f"loop {loop!r} is not one of {', '.join(LOOPS)}")
        self.loop = loop
        self.used_loop = ""
        """The loop the last :meth:`run` took: ``native`` or ``python``."""

    def run(self, system: System, t0: float, h: float, steps: int, signals: SignalRows,
            observe: StepObserver, record: ChunkRecord | None = None) -> None:
        """Step the system from its initial outputs; FMU errors propagate (the steps before
        the failing one are recorded and observed).

        Parameters
        ----------
        signals : callable
            ``signals(begin, end)``: the scenario's signal rows of those steps.
        observe : callable
            ``observe(k, t_k)`` after step k (every step, or the last of each chunk).
        record : ChunkRecord, optional
            Gets the frame after every step, one chunk of rows at a time.
        """
        ports = system.ordered_ports()
        _read_outputs(ports)  # initial outputs, for connections against the order / step 0
        native = None
        if self.loop != "python":
            native = NativeLoop.for_system(system, required=self.loop == "native")
        self.used_loop = "native" if native is not None else "python"
        if native is not None:
            native.run(self.jacobi, t0, h, steps, signals, observe, record)
            return
        frame = np.frombuffer(system.frame, dtype=np.float64, count=system.frame_size)
        chunk = len(record.buffer) if record is not None else CHUNK
        for begin in range(0, steps, chunk):
            end = min(begin + chunk, steps)
            rows = np.asarray(signals(begin, end)).tolist()  # floats, not numpy scalars, into ctypes
            recorded = begin
            try:
                for k in range(begin, end):
                    t = t0 + k * h
                    self._step(ports, t, h, rows[k - begin])
                    if record is not None:
                        record.buffer[k - begin] = frame
                    recorded = k + 1
                    observe(k, t)
            except BaseException:  # a failed step or an interrupt: keep what was computed
                if record is not None and recorded > begin:
                    try:
                        record.commit(begin, recorded)
                    except Exception:  # noqa: BLE001 - the step's error is the one to report
                        pass
                raise
            if record is not None:
                record.commit(begin, end)

    @abstractmethod
    def _step(self, ports: list[Port], t: float, h: float, row: Sequence[float]) -> None:
        """One communication step of the Python loop."""


def _read_outputs(ports: Sequence[Port]) -> None:
    for port in ports:
        port.slave.get_reals(port.out_vrs, port.out_values)


class GaussSeidel(Algorithm):
    """Sequential stepping in the system's order."""

    name = "gauss-seidel"
    jacobi = False

    def _step(self, ports, t, h, row):
        for port in ports:
            port.load_inputs(row)
            slave = port.slave
            slave.set_reals(port.in_vrs, port.in_values)
            slave.do_step(t, h)
            slave.get_reals(port.out_vrs, port.out_values)


class Jacobi(Algorithm):
    """Parallel-style stepping: all inputs from the previous step's outputs."""

    name = "jacobi"
    jacobi = True

    def _step(self, ports, t, h, row):
        for port in ports:
            port.load_inputs(row)
        for port in ports:
            port.slave.set_reals(port.in_vrs, port.in_values)
            port.slave.do_step(t, h)
        _read_outputs(ports)


ALGORITHMS: dict[str, type[Algorithm]] = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}
