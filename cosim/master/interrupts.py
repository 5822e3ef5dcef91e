"""Ctrl-C (and SIGTERM, which the command line treats alike) during a run: recorded when
it arrives and acted on by the master between steps.

Python runs a signal's handler in whatever Python code is running, and during a run that
is mostly an FMU's code inside pythonfmu, where a KeyboardInterrupt that escapes leaves the
FMU instance destroyed and the host crashing on its next call (SIGSEGV, seen). The slaves
catch it in their own calls, but not in the first instruction of a call; so while a run
steps, a signal only sets a flag, and the master raises KeyboardInterrupt in its own code
after the step (Python loop) or the chunk of steps (native loop) in progress: at most a few
milliseconds later, or one step of a device in the loop. A second signal more than
:data:`FORCE_AFTER` seconds after the first raises at once, wherever the code is (for a step
that does not end; a device is stopped by its slave before the interrupt goes on), and a
quick double press is taken as one.
"""
from __future__ import annotations

import signal
import threading
import time
from types import FrameType

DEFERRED = (signal.SIGINT, signal.SIGTERM)
"""The signals held back during a run (the command line turns SIGTERM into Ctrl-C)."""
FORCE_AFTER = 1.0
"""Seconds after the first signal from which a second one raises at once."""


class DeferredInterrupts:
    """Context manager: while it is active, SIGINT and SIGTERM are recorded in
    :attr:`requested`, and :meth:`check` raises KeyboardInterrupt for them.

    Only in the main thread (the only one Python delivers signals to), and only for a
    signal whose handler is a Python function: one that is ignored (a study's pool worker
    ignores Ctrl-C) or left to the system stays so.
    """

    def __init__(self) -> None:
        self.requested: int | None = None
        """A signal that arrived and :meth:`check` has not acted on yet, or None."""
        self._first_at = 0.0
        self._previous: dict[int, object] = {}

    def __enter__(self) -> DeferredInterrupts:
        if threading.current_thread() is threading.main_thread():
            try:
                for signum in DEFERRED:
                    handler = signal.getsignal(signum)
                    if callable(handler):
                        self._previous[signum] = handler
                        signal.signal(signum, self._record)
            except BaseException:
                self._restore()
                raise
        return self

    def _record(self, signum: int, frame: FrameType | None) -> None:
        if self.requested is None:
            self.requested, self._first_at = signum, time.monotonic()
        elif time.monotonic() - self._first_at > FORCE_AFTER:
            self._act(signum)

    def check(self) -> None:
        """Act on a signal that arrived: run the handler it had before (for Ctrl-C, and for
        SIGTERM under the command line, that raises KeyboardInterrupt)."""
        if self.requested is not None:
            self._act(self.requested)

    def _act(self, signum: int) -> None:
        self.requested = None
        handler = self._previous.get(signum, signal.default_int_handler)
        handler(signum, None)

    def _restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def __exit__(self, *exc_info) -> None:
        self._restore()
