"""Ctrl-C (and SIGTERM, which the command line treats alike) during a run: recorded when
it arrives and acted on by the master between steps.

Python runs a signal's handler in whatever Python code is running, and during a run that
is mostly an FMU's code inside pythonfmu, where a KeyboardInterrupt that escapes leaves the
FMU instance destroyed and the host crashing on its next call (SIGSEGV, seen). The slaves
catch it in their own calls, but not in the first instruction of a call; so while a run
steps, a signal only sets a flag, and the master raises KeyboardInterrupt in its own code
after the step (Python loop) or the chunk of steps (native loop) in progress: at most a few
milliseconds later, or one step of a device in the loop. A second signal raises at once,
wherever the code is (for a step that does not end).
"""
from __future__ import annotations

import signal
import threading
from types import FrameType

DEFERRED = (signal.SIGINT, signal.SIGTERM)


class DeferredInterrupts:
    """Context manager: while it is active, SIGINT and SIGTERM are recorded in
    :attr:`requested`, and :meth:`check` raises KeyboardInterrupt for them.

    Only in the main thread (the only one Python delivers signals to), and only for a
    signal whose handler is a Python function: one that is ignored (a study's pool worker
    ignores Ctrl-C) or left to the system stays so.
    """

    def __init__(self) -> None:
        self.requested: int | None = None
        """The first signal that arrived, or None."""
        self._previous: dict[int, object] = {}

    def __enter__(self) -> DeferredInterrupts:
        if threading.current_thread() is threading.main_thread():
            for signum in DEFERRED:
                handler = signal.getsignal(signum)
                if callable(handler):
                    self._previous[signum] = handler
                    signal.signal(signum, self._record)
        return self

    def _record(self, signum: int, frame: FrameType | None) -> None:
        if self.requested is not None:
            self._restore()
            raise KeyboardInterrupt(f"signal {signum}, a second time")
        self.requested = signum

    def check(self) -> None:
        """Raise KeyboardInterrupt if a signal arrived."""
        if self.requested is not None:
            raise KeyboardInterrupt(f"signal {self.requested}")

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def __exit__(self, *exc_info) -> None:
        self._restore()
