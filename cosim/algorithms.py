"""Fixed-step master algorithms: Gauss-Seidel and Jacobi.

Both run at t_k = t0 + k*h (never accumulated). In each step every slave gets its inputs
copied from its sources' output buffers and from the scenario's signal row k, steps, and its
outputs are read back into its buffer.

- Gauss-Seidel steps the slaves in the system's order; a slave sees the outputs its
  predecessors produced in this same step (the controller samples y(t_k), the plant then
  receives u_k: no delay, as on a real-time target).
- Jacobi sets every slave's inputs from the outputs of the previous step, then steps them all:
  each connection adds one step of delay (what libcosim and fmpy.ssp do).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable, Sequence

from .system import Port, System

StepObserver = Callable[[int, float], None]


class Algorithm(ABC):
    """Advance a system over ``steps`` communication steps."""

    name: str

    @abstractmethod
    def run(self, system: System, t0: float, h: float, steps: int,
            signals: Sequence[Sequence[float]], observe: StepObserver) -> None:
        """Step the system; call ``observe(k, t_k)`` after step k. FMU errors propagate."""


def _load_inputs(port: Port, row: Sequence[float]) -> None:
    values = port.in_values
    for i, source, j in port.links:
        values[i] = source[j]
    for i, column in port.signal_links:
        values[i] = row[column]


def _read_outputs(ports: Sequence[Port]) -> None:
    for port in ports:
        port.slave.get_reals(port.out_vrs, port.out_values)


class GaussSeidel(Algorithm):
    """Sequential stepping in the system's order."""

    name = "gauss-seidel"

    def run(self, system, t0, h, steps, signals, observe):
        ports = system.ordered_ports()
        _read_outputs(ports)  # initial outputs, for connections against the order
        for k in range(steps):
            t = t0 + k * h
            row = signals[k]
            for port in ports:
                _load_inputs(port, row)
                slave = port.slave
                slave.set_reals(port.in_vrs, port.in_values)
                slave.do_step(t, h)
                slave.get_reals(port.out_vrs, port.out_values)
            observe(k, t)


class Jacobi(Algorithm):
    """Parallel-style stepping: all inputs from the previous step's outputs."""

    name = "jacobi"

    def run(self, system, t0, h, steps, signals, observe):
        ports = system.ordered_ports()
        _read_outputs(ports)  # step 0 uses the outputs of initialisation
        for k in range(steps):
            t = t0 + k * h
            row = signals[k]
            for port in ports:
                _load_inputs(port, row)
            for port in ports:
                port.slave.set_reals(port.in_vrs, port.in_values)
                port.slave.do_step(t, h)
            _read_outputs(ports)
            observe(k, t)


ALGORITHMS: dict[str, type[Algorithm]] = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}
