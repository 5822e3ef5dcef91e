"""The master's step loop in C (``cosim/native/step_loop.c``): the same schemes as the
Python loop of :mod:`cosim.algorithms`, bit for bit, without a Python call or a ctypes
conversion between two FMI calls.

The library has no Python headers and no build step at install time: it is compiled on
first use with the machine's C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang``) into a
cache folder (``$COSIM_CACHE_DIR``, else ``~/.cache/ipbsmc-aero2``), under a name that
hashes the source and the flags. Without a compiler the master uses the Python loop; only
``--loop native`` makes that an error.

It is loaded with :class:`ctypes.PyDLL`, so the GIL stays held across the loop: a pythonfmu
FMU's ``PyGILState_Ensure`` then finds it held instead of taking it back from a released
state at each of its six calls per step.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .exceptions import ConfigError
from .system import System

SOURCE = Path(__file__).parent / "native" / "step_loop.c"
FLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
"""No fused multiply-add: t_k = t0 + k*h and every copy must round as Python's do."""
CHUNK = 250
"""Steps per call into C: between two chunks the observers run (progress, Ctrl-C)."""
LOOPS = ("auto", "native", "python")
"""``auto``: native when a C compiler is there and every slave exposes its FMI functions."""

_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")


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


_library: ctypes.PyDLL | None = None
_unavailable: str | None = None


def cache_dir() -> Path:
    """Where the compiled loop is kept."""
    configured = os.environ.get("COSIM_CACHE_DIR")
    if configured:
        return Path(configured)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ipbsmc-aero2"


def _compiler() -> str | None:
    configured = os.environ.get("CC")
    if configured:
        return shutil.which(configured)
    return next((found for name in ("cc", "gcc", "clang") if (found := shutil.which(name))), None)


def _compile(target: Path) -> None:
    compiler = _compiler()
    if compiler is None:
        raise OSError("no C compiler found (set CC)")
    target.parent.mkdir(parents=True, exist_ok=True)
    # Compile to a private name, then rename: parallel study workers may all get here.
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(tmp) / target.name
        done = subprocess.run([compiler, *FLAGS, "-o", str(built), str(SOURCE)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            said = (done.stderr or done.stdout).strip().splitlines()
            raise OSError(f"{compiler} failed ({said[-1] if said else f'exit {done.returncode}'})")
        os.replace(built, target)


def load_library() -> ctypes.PyDLL | None:
    """The compiled loop (compiling it if needed), or None; :func:`unavailable_reason` says
    why not."""
    global _library, _unavailable
    if _library is not None or _unavailable is not None:
        return _library
    key = hashlib.sha256(SOURCE.read_bytes() + " ".join(FLAGS).encode()
                         + platform.machine().encode()).hexdigest()[:16]
    target = cache_dir() / f"step_loop-{key}.so"
    try:
        if not target.exists():
            _compile(target)
        try:
            library = ctypes.PyDLL(str(target))
        except OSError:  # a damaged cache entry (a full disk, say): build it once more
            _compile(target)
            library = ctypes.PyDLL(str(target))
    except OSError as exc:
        _unavailable = str(exc)
        return None
    library.run_steps.restype = ctypes.c_long
    library.run_steps.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int,
                                  ctypes.c_double, ctypes.c_double, ctypes.c_long,
                                  ctypes.c_long, ctypes.c_void_p, ctypes.c_size_t,
                                  ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                                  ctypes.c_void_p]
    _library = library
    return library


def unavailable_reason() -> str | None:
    """Why :func:`load_library` returned None (None if it did not)."""
    return _unavailable


def _array(ctype, values: list) -> ctypes.Array:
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
        """The loop for ``system``, or None when it cannot run it (no compiler, or a slave
        without FMI function pointers); with ``required``, that is a ConfigError instead."""
        library = load_library()
        problem = None if library is not None else f"it cannot be built: {unavailable_reason()}"
        if problem is None:
            lacking = [p.name for p in system.ordered_ports() if p.slave.fmi_functions() is None]
            if lacking:
                problem = f"{', '.join(lacking)} exposes no FMI functions"
        if problem is None:
            return cls(library, system)
        if required:
            raise ConfigError(f"--loop native: the native step loop is unavailable, {problem} "
                              f"(use --loop python)")
        return None

    def run(self, jacobi: bool, t0: float, h: float, steps: int, signals: np.ndarray,
            observe: Callable[[int, float], None], record: np.ndarray | None) -> None:
        """Steps 0 .. steps-1 in chunks of :data:`CHUNK`; ``observe(k, t_k)`` after each
        chunk with its last step. A failing FMI call raises the slave's FMUError after the
        steps before it were recorded and observed."""
        signals = np.ascontiguousarray(signals, dtype=np.float64)
        if signals.ndim != 2 or len(signals) < steps:
            raise ValueError(f"signals must have one row per step ({steps}), got shape "
                             f"{signals.shape}")
        system = self._system
        if record is not None and (record.dtype != np.float64 or not record.flags.c_contiguous
                                   or record.shape[1] != system.frame_size or len(record) < steps):
            raise ValueError(f"record must be a C-contiguous float64 array of at least "
                             f"{steps} x {system.frame_size}")
        fault = _Fault()
        record_address = record.ctypes.data if record is not None else None
        frame = ctypes.addressof(system.frame)
        columns = signals.shape[1]
        for begin in range(0, steps, CHUNK):
            end = min(begin + CHUNK, steps)
            done = self._library.run_steps(ctypes.addressof(self._table), len(self._table),
                                           int(jacobi), t0, h, begin, end, signals.ctypes.data,
                                           columns, frame, system.frame_size, record_address,
                                           ctypes.byref(fault))
            if done > begin:
                observe(done - 1, t0 + (done - 1) * h)
            if done < end:
                slave = self._ports[fault.port].slave
                raise slave.step_failed(_CALLS[fault.call], fault.status, t0 + fault.step * h)
