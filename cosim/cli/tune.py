"""The ``tune`` command."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.studies.file import shipped_names
from cosim.studies.tune import DEFAULT_TUNE_OUT, load_tune, tune

from .study import add_engine_options, check_out_dir, check_workers


def register(subparsers) -> None:
    """Add the ``tune`` command."""
    parser = subparsers.add_parser(
        "tune", help="tune gains against an objective (differential evolution)",
        description="Minimise a weighted sum of IAE, effort and total variation over the "
                    "parameters of a tune file; write the best gains and the history.")
    parser.add_argument("file", help="tune file (.toml) or shipped name: "
                                      + ", ".join(shipped_names("tune")))
    parser.add_argument("--out", type=Path, help=f"output folder (default: ./{DEFAULT_TUNE_OUT}/<name>)")
    add_engine_options(parser)
    parser.set_defaults(handler=tune_command)


def tune_command(args: argparse.Namespace) -> int:
    """``python -m cosim tune FILE``."""
    check_workers(args)
    spec = load_tune(args.file)
    return tune(spec, check_out_dir(args.out or DEFAULT_TUNE_OUT / spec.name), args)
