"""``python -m cosim``: see :mod:`cosim.cli`."""
import signal
import sys


def _terminated(signum, frame) -> None:
    sys.stderr.write("error: terminated (SIGTERM)\n")  # while the command line loads
    raise SystemExit(143)


if __name__ == "__main__":
    # Ctrl-C or SIGTERM in the half second the imports take: one line and the usual exit
    # status, not a traceback (cosim.cli.main takes both over once it runs). SIGINT that
    # came ignored (a shell's background job) is taken back first of all: a `kill -INT` in
    # those imports was dropped, and the command then ran to its end with exit 0.
    signal.signal(signal.SIGTERM, _terminated)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        from .cli import console_main
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        raise SystemExit(130) from None
    console_main()
