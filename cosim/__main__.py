"""``python -m cosim``: see :mod:`cosim.cli`."""
import signal
import sys


def _terminated(signum, frame) -> None:
    sys.stderr.write("error: terminated (SIGTERM)\n")  # while the command line loads
    raise SystemExit(143)


if __name__ == "__mp_main__":  # a spawned study worker, importing this module first
    # Ctrl-C to the process group is the main process's to act on; ignored from here on, a
    # worker that is still starting prints no traceback (its pool initializer ignores it
    # too, later).
    signal.signal(signal.SIGINT, signal.SIG_IGN)

if __name__ == "__main__":
    # Ctrl-C or SIGTERM in the half second the imports take: one line and the usual exit
    # status, not a traceback (cosim.cli.main takes both over once it runs).
    signal.signal(signal.SIGTERM, _terminated)
    try:
        from .cli import console_main
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        raise SystemExit(130) from None
    console_main()
