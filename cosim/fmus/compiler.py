"""Compiling the project's C sources with the machine's C compiler: the master's native step
loop (:mod:`cosim.master.native.build`) and the FMUs' native loader (:mod:`cosim.fmus.native`).

There is no build step at install time: a source is compiled when first needed with ``$CC``
(which may carry words, ``ccache gcc``), else the first of ``cc``, ``gcc`` and ``clang`` on
the PATH, into the cache folder (:func:`fmu_src.paths.cache_dir`) under a name that hashes
the source and the flags, and is used from there only if this user owns it and no one else
can write it or its folder.
"""
from __future__ import annotations

import hashlib
import os
import platform
import shlex
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

from fmu_src.paths import cache_dir


def compiler() -> list[str]:
    """The compiler command: ``$CC``, else the first of cc, gcc and clang on the PATH.

    Raises
    ------
    OSError
        If there is none.
    """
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


def compile_library(source: Path, target: Path, flags: Sequence[str],
                    libraries: Sequence[str] = ()) -> None:
    """Compile ``source`` with ``flags`` into ``target``, linked with ``libraries``
    (``-ldl`` ...), which appear after the source as linkers want.

    Raises
    ------
    OSError
        If there is no compiler or it fails (with its last line of output).
    """
    command = compiler()
    target.parent.mkdir(parents=True, exist_ok=True)
    # Compile to a private name, then rename: parallel processes may all get here.
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(tmp) / target.name
        done = subprocess.run([*command, *flags, "-o", str(built), str(source), *libraries],
                              capture_output=True, text=True)
        if done.returncode != 0:
            said = (done.stderr or done.stdout).strip().splitlines()
            raise OSError(f"{' '.join(command)} failed "
                          f"({said[-1] if said else f'exit {done.returncode}'})")
        os.replace(built, target)


def check_trusted(path: Path) -> None:
    """Raise OSError unless ``path`` is owned by this user and writable by no one else: a
    library someone else could have planted or replaced is never used (and the folder it
    is in must not let anyone else replace it)."""
    info = path.stat()
    if info.st_uid != os.getuid():
        raise OSError(f"{path} is owned by user {info.st_uid}, not by this user: not loaded")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise OSError(f"{path} is writable by others (mode {stat.filemode(info.st_mode)}): "
                      f"not loaded")


def cached_library(source: Path, flags: Sequence[str], libraries: Sequence[str] = ()) -> Path:
    """The compiled ``source`` in the cache folder, compiled first if it is not there.

    Raises
    ------
    OSError
        If it cannot be compiled, or the cached file or its folder is not trusted
        (:func:`check_trusted`).
    RuntimeError
        If the cache folder cannot be named (no home directory).
    """
    key = hashlib.sha256(source.read_bytes() + " ".join([*flags, *libraries]).encode()
                         + platform.machine().encode()).hexdigest()[:16]
    target = cache_dir() / f"{source.stem}-{key}.so"
    if not target.exists():
        compile_library(source, target, flags, libraries)
    for trusted in (target.parent, target):
        check_trusted(trusted)
    return target
