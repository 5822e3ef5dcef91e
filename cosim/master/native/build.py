"""Building and loading the native step loop (``cosim/master/native/step_loop.c``, run by
:mod:`cosim.master.native.loop`).

The library has no Python headers and no build step at install time: it is compiled on
first use with the machine's C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang``) into a
cache folder (``$COSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/ipbsmc-aero2``, else
``~/.cache/ipbsmc-aero2``), under a name that hashes the source and the flags
(:mod:`cosim.fmus.compiler`, which the FMUs' native loader shares). Without a compiler
:func:`load_library` returns None and says why.

It is loaded with :class:`ctypes.PyDLL`, so the GIL stays held across the loop: a pythonfmu
FMU's ``PyGILState_Ensure`` then finds it held instead of taking it back from a released
state at each of its six calls per step.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

from cosim.fmus.compiler import cached_library, compile_library

SOURCE = Path(__file__).parent / "step_loop.c"
FLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
"""No fused multiply-add: t_k = t0 + k*h and every copy must round as Python's do."""


_library: ctypes.PyDLL | None = None
_unavailable: str | None = None


def load_library() -> ctypes.PyDLL | None:
    """The compiled loop (compiling it if needed), or None; :func:`unavailable_reason` says
    why not."""
    global _library, _unavailable
    if _library is not None or _unavailable is not None:
        return _library
    try:
        target = cached_library(SOURCE, FLAGS)  # Path.home() may raise RuntimeError
        try:
            library = ctypes.PyDLL(str(target))
        except OSError:  # a damaged cache entry (a full disk, say): build it once more
            compile_library(SOURCE, target, FLAGS)
            library = ctypes.PyDLL(str(target))
    except (OSError, RuntimeError) as exc:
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
