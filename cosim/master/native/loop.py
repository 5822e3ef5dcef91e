"""The master's step loop in C (``cosim/master/native/step_loop.c``): the same schemes as the
Python loop of :mod:`cosim.master.algorithms`, bit for bit, without a Python call or a ctypes
conversion between two FMI calls. :mod:`cosim.master.native.build` compiles and loads it; without
a compiler the master uses the Python loop, and only ``--loop native`` makes that an error.
"""
from __future__ import annotations

import ctypes
from typing import Any, Callable

import numpy as np

from cosim.exceptions import ConfigError
from cosim.hil.device import is_device
from cosim.master.slave import STEP_CALLS
from cosim.master.system import System

from .build import load_library, unavailable_reason

CHUNK = 250
"""Steps per call into C: between two chunks the observers run (progress, Ctrl-C)."""
LOOPS = ("auto", "native", "python")
"""``auto``: native when a C compiler is there and every slave exposes its FMI functions."""


class _Port(ctypes.Structure):
    """``port_t`` of step_loop.c."""

    _fields_ = [("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("do_step", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
                ("in_vrs", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("in_values", ctypes.c_void_p), ("out_vrs", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("out_values", ctypes.c_void_p),
                ("n_links", ctypes.c_size_t), ("link_input", ctypes.c_void_p),
                ("link_source", ctypes.c_void_p), ("n_signals", ctypes.c_size_t),
                ("signal_input", ctypes.c_void_p), ("signal_column", ctypes.c_void_p)]


class _Fault(ctypes.Structure):
    """``fault_t`` of step_loop.c."""

    _fields_ = [("step", ctypes.c_long), ("port", ctypes.c_int), ("call", ctypes.c_int),
                ("status", ctypes.c_int)]


def _array(ctype: type, values: list) -> ctypes.Array:
    return (ctype * max(len(values), 1))(*values)


class NativeLoop:
    """A system's ports laid out for step_loop.c; built once per run.

    Use :meth:`for_system`, which returns None where the loop cannot run.
    """

    def __init__(self, library: ctypes.PyDLL, system: System) -> None:
        self._library = library
        self._system = system
        self._ports = system.ordered_ports()
        self._table = (_Port * len(self._ports))()
        self._keep = []  # the arrays the table points into
        double = ctypes.sizeof(ctypes.c_double)
        for entry, port in zip(self._table, self._ports):
            functions = port.slave.fmi_functions()
            link_input = _array(ctypes.c_size_t, [i for i, _, _ in port.links])
            link_source = _array(ctypes.c_void_p, [ctypes.addressof(source) + j * double
                                                   for _, source, j in port.links])
            signal_input = _array(ctypes.c_size_t, [i for i, _ in port.signal_links])
            signal_column = _array(ctypes.c_size_t, [c for _, c in port.signal_links])
            self._keep += [link_input, link_source, signal_input, signal_column]
            entry.component, entry.set_real, entry.do_step, entry.get_real = functions
            entry.in_vrs, entry.n_in = ctypes.addressof(port.in_vrs), len(port.in_vrs)
            entry.in_values = ctypes.addressof(port.in_values)
            entry.out_vrs, entry.n_out = ctypes.addressof(port.out_vrs), len(port.out_vrs)
            entry.out_values = ctypes.addressof(port.out_values)
            entry.n_links, entry.link_input = len(port.links), ctypes.addressof(link_input)
            entry.link_source = ctypes.addressof(link_source)
            entry.n_signals = len(port.signal_links)
            entry.signal_input = ctypes.addressof(signal_input)
            entry.signal_column = ctypes.addressof(signal_column)

    @classmethod
    def for_system(cls, system: System, required: bool = False) -> NativeLoop | None:
        """The loop for ``system``, or None when it cannot run it (no compiler, a slave
        without FMI function pointers, or a device in the loop, whose timing is read after
        every step); with ``required``, that is a ConfigError instead."""
        library = load_library()
        problem = None if library is not None else f"it cannot be built: {unavailable_reason()}"
        ports = system.ordered_ports()
        if problem is None:
            lacking = [p.name for p in ports if p.slave.fmi_functions() is None]
            devices = [p.name for p in ports if is_device(p.slave)]
            if lacking:
                problem = f"{', '.join(lacking)} exposes no FMI functions"
            elif devices:
                problem = f"{', '.join(devices)} is a device in the loop (stepped by the Python loop)"
        if problem is None:
            return cls(library, system)
        if required:
            raise ConfigError(f"--loop native: the native step loop is unavailable, {problem} "
                              f"(use --loop python)")
        return None

    def run(self, jacobi: bool, t0: float, h: float, steps: int,
            signals: Callable[[int, int], np.ndarray], observe: Callable[[int, float], None],
            record: Any) -> None:
        """Steps 0 .. steps-1 in chunks of :data:`CHUNK` (or of the record's buffer).

        Parameters
        ----------
        jacobi : bool
            Jacobi (True) or Gauss-Seidel (False), as in :mod:`cosim.master.algorithms`.
        t0, h : float
            Start time and communication step, s: step k runs at t0 + k*h.
        steps : int
        signals : callable
            ``signals(begin, end)``: one row per step, one column per signal of the system.
        observe : callable
            ``observe(k, t_k)`` after each chunk, with its last step.
        record : ChunkRecord or None
            :class:`cosim.master.algorithms.ChunkRecord`: its ``buffer`` (chunk x frame size,
            C-contiguous float64, writable) gets the frames, ``commit`` each chunk's rows.

        Raises
        ------
        FMUError
            The failing slave's, after the steps before it were recorded and observed.
        """
        system = self._system
        buffer = record.buffer if record is not None else None
        if buffer is not None and (buffer.ndim != 2 or buffer.dtype != np.float64
                                   or not buffer.flags.c_contiguous or not buffer.flags.writeable
                                   or buffer.shape[1] != system.frame_size or len(buffer) < 1):
            raise ValueError(f"the record buffer must be a writable C-contiguous float64 "
                             f"array of rows of {system.frame_size}")
        chunk = len(buffer) if buffer is not None else CHUNK
        fault = _Fault()
        record_address = buffer.ctypes.data if buffer is not None else None
        frame = ctypes.addressof(system.frame)
        for begin in range(0, steps, chunk):
            end = min(begin + chunk, steps)
            rows = np.ascontiguousarray(signals(begin, end), dtype=np.float64)
            if rows.ndim != 2 or len(rows) != end - begin or rows.shape[1] < len(system.signal_names):
                raise ValueError(f"signals({begin}, {end}) must have {end - begin} rows and "
                                 f"{len(system.signal_names)} columns, got shape {rows.shape}")
            done = self._library.run_steps(ctypes.addressof(self._table), len(self._table),
                                           int(jacobi), t0, h, begin, end, rows.ctypes.data,
                                           rows.shape[1], frame, system.frame_size,
                                           record_address, ctypes.byref(fault))
            if done > begin:
                if record is not None:
                    record.commit(begin, done)
                observe(done - 1, t0 + (done - 1) * h)
            if done < end:
                slave = self._ports[fault.port].slave
                raise slave.step_failed(STEP_CALLS[fault.call], fault.status, t0 + fault.step * h)
