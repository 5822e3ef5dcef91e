"""Command line: ``python -m cosim [COMMAND]``.

One module per command in this package, each with a ``register(subparsers)`` that adds its
parser and sets its handler; :data:`COMMANDS` lists them in the order ``--help`` shows.
"""
from __future__ import annotations

import argparse
import atexit
import os
import signal
import sys
import traceback

from cosim.exceptions import BuildError, ConfigError, FMUError, ParameterError

from . import (build, claims, compare, emulator, export_ssp, gap, identify, linear, margins,
               replay, run, study, tune)

COMMANDS = (build, run, study, margins, tune, compare, claims, gap, linear, replay, identify,
            emulator, export_ssp)
USER_ERRORS = (BuildError, ConfigError, FMUError, ParameterError, OSError)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, as every other error of the
    command line is (argparse prints the whole usage, 4 to 14 lines, first); ``--help``
    gives the usage. Its subcommands' parsers are of this class too."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def make_parser() -> argparse.ArgumentParser:
    """The argument parser with every command."""
    parser = OneLineParser(
        prog="python -m cosim",
        description="IPBSMC of the Quanser Aero 2 as FMI co-simulation. Without a command: "
                    "build the FMUs if needed and reproduce the paper's simulation study "
                    "(undisturbed and disturbed cases).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    run.add_common_options(parser)
    parser.set_defaults(handler=run.default_command)
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    for module in COMMANDS:
        module.register(subparsers)
    for command in subparsers.choices.values():
        # --debug after the command too; SUPPRESS keeps one given before it
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help="show tracebacks of errors")
    parser.command_names = tuple(subparsers.choices)
    parser.command_options = {name: set(command._option_string_actions)
                              for name, command in subparsers.choices.items()}
    return parser


def misplaced_option(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """An option of the default job given before a command, where the command would
    ignore it (``python -m cosim --out r run``): the one-line error, or None."""
    for i, token in enumerate(argv):
        if token in parser.command_names:
            early = [a for a in argv[:i] if a.startswith("-") and a.split("=")[0] != "--debug"]
            if early:
                name = early[0].split("=")[0]
                if name not in parser.command_options[token]:
                    return (f"{name} before the command '{token}' would be ignored, and "
                            f"'{token}' has no {name} (see python -m cosim {token} --help)")
                return (f"{name} before the command '{token}' would be ignored: give it after "
                        f"the command (python -m cosim {token} {name} ...)")
            return None
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    try:  # Ctrl-C while the commands register: one line, not a traceback
        parser = make_parser()
        argv = sys.argv[1:] if argv is None else list(argv)
        problem = misplaced_option(parser, argv)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    # SIGTERM (a scheduler, `kill`) stops like Ctrl-C: devices zeroed, results written, and
    # exit 143. SIGINT too, even where it came ignored: a shell starts its background jobs
    # so, to keep the terminal's Ctrl-C from them, and `kill -INT` must still stop a run.
    global _terminated
    _terminated = False
    try:
        previous = signal.signal(signal.SIGTERM, _terminate_as_interrupt)
        previous_int = signal.getsignal(signal.SIGINT)
        if previous_int is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread: leave signals to the caller
        previous = previous_int = None
    try:
        status = args.handler(args)
        return 143 if status == 130 and _terminated else status
    except USER_ERRORS as exc:
        if args.debug:
            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted" if not _terminated else "error: terminated (SIGTERM)",
              file=sys.stderr)
        return 143 if _terminated else 130
    finally:
        if previous is not None:  # a caller in the same process gets its handlers back
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)


def console_main() -> None:
    """The process entry point (``python -m cosim``, the ``cosim`` script): :func:`main`,
    then exit without the interpreter's teardown.

    A pythonfmu FMU's library tears its own interpreter state down when the process exits,
    and in a Python host that races CPython's finalisation: the process aborted now and
    then at exit ("corrupted double-linked list", SIGABRT) after everything was written,
    in studies and in the test suite. So the exit hooks registered with :mod:`atexit` run
    (the HIL slave's device stop among them), and the process then leaves with
    ``os._exit``, skipping the finalisation and the libraries' destructors.
    """
    status = main()
    try:
        atexit._run_exitfuncs()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


_terminated = False
"""Whether the interruption being handled came from SIGTERM (exit 143) or Ctrl-C (130)."""


def _terminate_as_interrupt(signum, frame) -> None:
    global _terminated
    _terminated = True
    raise KeyboardInterrupt(f"signal {signum}")
