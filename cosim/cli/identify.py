"""The ``identify`` command: the plant's parameters fitted to a log, written as a parameter
set (cosim/logs/identify.py, docs/twin.md)."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from cosim.defaults import IDENTIFY_OUT
from cosim.exceptions import ConfigError
from cosim.logs.free import DEFAULT_PARAMETERS, FREE
from cosim.logs.segments import MAX_ITERATIONS, SEGMENT

from .study import check_out_dir


def register(subparsers) -> None:
    """Add the ``identify`` command."""
    parser = subparsers.add_parser(
        "identify", help="fit the plant's parameters to a log; write them as a parameter set",
        description="Fit plant parameters to a log by nonlinear least squares on the "
                    "simulated against the recorded angles (short segments, each from the "
                    "log's state), starting from the aero2 set; print each value with its "
                    "standard error and the residual in encoder counts; write identified.toml "
                    "(a parameter set: replay --plant-set, a scenario's parameter_set, "
                    "--emulator-preset) and identify.json. A log too short, without "
                    "excitation on an axis the parameters need, or that cannot pin one of "
                    "them is refused.")
    parser.add_argument("log", type=Path, help="the log (docs/twin.md): a lab's, or run --log's")
    parser.add_argument("--params", metavar="NAMES",
                        help=f"comma-separated parameters to fit (default "
                             f"{','.join(DEFAULT_PARAMETERS)}; any of {', '.join(FREE)})")
    parser.add_argument("--out", type=Path,
                        help=f"output folder (default: ./{IDENTIFY_OUT}/<log name>)")
    parser.add_argument("--segment", type=float, default=SEGMENT, metavar="S",
                        help=f"s per segment (default {SEGMENT:g})")
    parser.add_argument("--max-iterations", type=int, default=MAX_ITERATIONS, metavar="N",
                        help=f"Jacobians the fit may compute in each stage, each one "
                             f"simulation per parameter and two (default {MAX_ITERATIONS})")
    parser.set_defaults(handler=identify_command)


def identify_command(args: argparse.Namespace) -> int:
    """``python -m cosim identify LOG``."""
    if not (math.isfinite(args.segment) and args.segment > 0):
        raise ConfigError(f"--segment {args.segment}: must be finite and > 0 s")
    if args.max_iterations < 1:
        raise ConfigError(f"--max-iterations {args.max_iterations}: must be at least 1")
    from cosim.logs.format import read_log
    from cosim.logs.identify import identify, parse_names
    from cosim.logs.identify_report import table, write_fit

    names = parse_names(args.params)
    log = read_log(args.log)
    out = check_out_dir(args.out or IDENTIFY_OUT / log.path.stem)
    fit = identify(log, names, args.segment, max_iterations=args.max_iterations)
    toml, report = write_fit(fit, log, out)
    print(table(fit))
    for note in fit.notes:
        print(f"note: {note}")
    print(f"-> {toml} (python -m cosim replay {log.path} --plant-set {toml}), {report}")
    return 0
