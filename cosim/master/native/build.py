"""Building and loading the native step loop (``cosim/master/native/step_loop.c``, run by
:mod:`cosim.master.native.loop`).

The library has no Python headers and no build step at install time: it is compiled on
first use with the machine's C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang``) into a
cache folder (``$COSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/ipbsmc-aero2``, else
``~/.cache/ipbsmc-aero2``), under a name that hashes the source and the flags. Without a
compiler :func:`load_library` returns None and says why.

It is loaded with :class:`ctypes.PyDLL`, so the GIL stays held across the loop: a pythonfmu
FMU's ``PyGILState_Ensure`` then finds it held instead of taking it back from a released
state at each of its six calls per step.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path

from fmu_src.paths import cache_dir

SOURCE = Path(__file__).parent / "step_loop.c"
FLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
"""No fused multiply-add: t_k = t0 + k*h and every copy must round as Python's do."""


_library: ctypes.PyDLL | None = None
_unavailable: str | None = None


def _compiler() -> list[str]:
    """The compiler command: ``$CC`` (which may carry words, ``ccache gcc``), else the first
    of cc, gcc and clang on the PATH."""
    configured = shlex.split(os.environ.get("CC", ""))
    if configured:
        found = shutil.which(configured[0])
        if found is None:
            raise OSError(f"$CC names {configured[0]!r}, which is not on the PATH")
        return [found, *configured[1:]]
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found is not None:
            return [found]
    raise OSError("no C compiler found (cc, gcc or clang on the PATH, or $CC)")


def _compile(target: Path) -> None:
    compiler = _compiler()
    target.parent.mkdir(parents=True, exist_ok=True)
    # Compile to a private name, then rename: parallel study workers may all get here.
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(tmp) / target.name
        done = subprocess.run([*compiler, *FLAGS, "-o", str(built), str(SOURCE)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            said = (done.stderr or done.stdout).strip().splitlines()
            raise OSError(f"{' '.join(compiler)} failed "
                          f"({said[-1] if said else f'exit {done.returncode}'})")
        os.replace(built, target)


def _check_trusted(path: Path) -> None:
    """Raise OSError unless ``path`` is owned by this user and writable by no one else: a
    library someone else could have planted or replaced is never loaded (and the folder it
    is in must not let anyone else replace it)."""
    info = path.stat()
    if info.st_uid != os.getuid():
        raise OSError(f"{path} is owned by user {info.st_uid}, not by this user: not loaded")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise OSError(f"{path} is writable by others (mode {stat.filemode(info.st_mode)}): "
                      f"not loaded")


def load_library() -> ctypes.PyDLL | None:
    """The compiled loop (compiling it if needed), or None; :func:`unavailable_reason` says
    why not."""
    global _library, _unavailable
    if _library is not None or _unavailable is not None:
        return _library
    try:
        key = hashlib.sha256(SOURCE.read_bytes() + " ".join(FLAGS).encode()
                             + platform.machine().encode()).hexdigest()[:16]
        target = cache_dir() / f"step_loop-{key}.so"  # Path.home() may raise RuntimeError
        if not target.exists():
            _compile(target)
        for trusted in (target.parent, target):
            _check_trusted(trusted)
        try:
            library = ctypes.PyDLL(str(target))
        except OSError:  # a damaged cache entry (a full disk, say): build it once more
            _compile(target)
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
