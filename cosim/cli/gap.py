"""The ``gap`` command: the gap budget between the project's twin and the paper's hardware
figures, each non-ideality of the plant alone and in combination (docs/gap.md)."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import GAP_OUT

from .study import add_engine_options, check_out_dir, check_workers


def register(subparsers) -> None:
    """Add the ``gap`` command."""
    parser = subparsers.add_parser(
        "gap", help="which non-idealities explain the paper's hardware figures (gap budget)",
        description="Run IPBSMC with its tuned gains on the lab scenarios with each of the "
                    "plant's non-idealities alone at both ends of its plausible range "
                    "(cosim/gap/terms.toml), all together, and the combination an optimiser "
                    "finds closest to the paper's hardware figures; write gap.md (the table, "
                    "on the encoder and the true angles, beside the paper's figures), "
                    "gap.json, closest.toml (a parameter set) and runs.csv.")
    parser.add_argument("--out", type=Path, default=GAP_OUT,
                        help=f"output folder (default: ./{GAP_OUT})")
    parser.add_argument("--terms", type=Path,
                        help="terms file (default: the shipped terms.toml)")
    parser.add_argument("--resume", action="store_true", help="run only the runs not yet in runs.csv")
    add_engine_options(parser)
    parser.set_defaults(handler=gap_command)


def gap_command(args: argparse.Namespace) -> int:
    """``python -m cosim gap``."""
    check_workers(args)
    check_out_dir(args.out)
    from cosim.gap.study import run_gap

    return run_gap(args)
