"""A run's folder, ``<out>/<scenario>/``: one run at a time, never through a link.

:class:`RunFolder` makes the folder, refuses one that is a symbolic link (a run never writes
or deletes through one), takes an exclusive lock on it for the run's whole length (a second
run into the same folder is refused, in one line naming the process that holds it), and then
removes an earlier run's files, so that a run stopped before it writes leaves nothing that
could be taken for its own results. The lock is ``flock`` on a hidden file that stays in
the folder: the kernel releases it when the holder exits, however it exits, so a killed run
leaves no stale lock.
"""
from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.master.results_file import ensure_writable_dir

RUN_FILES = ("results.csv", "metrics.json", "hil_report.json", "tracking.png", "errors.png",
             "voltages.png", "disturbances.png", "sensing.png", "lyapunov.png")
"""What a run writes into its folder."""
LOCK_FILE = ".run.lock"
"""The file a run holds its lock on; it says which process and command hold it."""


class RunFolder:
    """The folder of one run: :meth:`claim` it, then use it as a ``with`` block, at whose
    end the claim is released (entering claims a folder not claimed yet)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        self._made: list[Path] = []  # the folders claim() made, deepest first

    def claim(self) -> "RunFolder":
        """Make the folder, lock it for this run and clear an earlier run's files.

        Raises
        ------
        ConfigError
            The folder is a symbolic link, or another run holds it.
        OSError
            The folder cannot be made or written.
        """
        if self.path.is_symlink():
            raise ConfigError(f"{self.path}: a symbolic link; a run never writes or deletes "
                              f"through one: remove the link or use another --out")
        self._made = [p for p in (self.path, *self.path.parents) if not p.exists()]
        ensure_writable_dir(self.path)
        fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 400).decode("utf-8", "replace").strip() or "another process"
            os.close(fd)
            raise ConfigError(f"{self.path}: another run is writing this folder ({holder}): "
                              f"wait for it to end or use another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {' '.join(sys.argv)}\n".encode("utf-8", "replace"))
        self._fd = fd
        self._clear()
        return self

    def __enter__(self) -> "RunFolder":
        return self if self._fd is not None else self.claim()

    def __exit__(self, exc_type, *exc_info) -> None:
        if self._fd is None:
            return
        # A run refused before it wrote anything (a value the FMU rejects at its start)
        # leaves no folder it made behind: only the lock file is in it (a folder that was
        # there before keeps its lock file).
        unused = exc_type is not None and self.path in self._made and \
            not any((self.path / n).exists() for n in RUN_FILES)
        if unused:
            (self.path / LOCK_FILE).unlink(missing_ok=True)
        os.close(self._fd)  # releases the lock
        self._fd = None
        for folder in self._made if unused else ():
            try:
                folder.rmdir()  # only if empty
            except OSError:
                break

    def _clear(self) -> None:
        """Remove an earlier run's files (a link among them is removed, not followed)."""
        for name in RUN_FILES:
            (self.path / name).unlink(missing_ok=True)
            for partial in self.path.glob(f".{name}.partial-*"):  # left by a killed run
                partial.unlink(missing_ok=True)
