"""The ``tune`` command."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import TUNE_OUT
from cosim.exceptions import ConfigError
from cosim.studies.file import shipped_names
from cosim.tomlfile import shown

from .study import add_engine_options, check_out_dir, check_workers


MAX_OPTIMIZER_SEEDS = 100
"""Most tunings ``--optimizer-seeds`` repeats (the shipped tunings are three)."""


def register(subparsers) -> None:
    """Add the ``tune`` command."""
    parser = subparsers.add_parser(
        "tune", help="tune gains against an objective (differential evolution)",
        description="Minimise a weighted sum of IAE, steady-state error, effort and total "
                    "variation over the parameters of a tune file; write the best gains and "
                    "the history.")
    parser.add_argument("file", help="tune file (.toml) or shipped name: "
                                      + ", ".join(shipped_names("tune")))
    parser.add_argument("--out", type=Path, help=f"output folder (default: ./{TUNE_OUT}/<name>)")
    parser.add_argument("--optimizer-seeds", type=int, default=1, metavar="N",
                        help="repeat the tuning with N optimiser seeds (the file's seed and "
                             "the next ones), each into seed_<k>/, and report the spread of the "
                             "best objective and gains (default: 1)")
    add_engine_options(parser)
    parser.set_defaults(handler=tune_command)


def tune_command(args: argparse.Namespace) -> int:
    """``python -m cosim tune FILE``."""
    check_workers(args)
    if not 1 <= args.optimizer_seeds <= MAX_OPTIMIZER_SEEDS:  # 401 digits ran until killed
        raise ConfigError(f"--optimizer-seeds {shown(args.optimizer_seeds)}: must be from 1 to "
                          f"{MAX_OPTIMIZER_SEEDS} (each is a whole tuning)")
    from cosim.studies.tune import load_tune, tune
    from cosim.studies.tune_seeds import tune_over_seeds

    spec = load_tune(args.file)
    out = check_out_dir(args.out or TUNE_OUT / spec.name)
    if args.optimizer_seeds == 1:
        return tune(spec, out, args)
    return tune_over_seeds(spec, out, args, args.optimizer_seeds)
