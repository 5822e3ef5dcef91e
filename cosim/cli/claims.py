"""The ``claims`` command: the paper's claims, each tested so that it could fail, and the
study's power against weakened controllers."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import CLAIMS_OUT
from cosim.exceptions import ConfigError

from .study import add_engine_options, check_out_dir, check_workers


def register(subparsers) -> None:
    """Add the ``claims`` command."""
    parser = subparsers.add_parser(
        "claims", help="test each of the paper's claims, and the study's power",
        description="Run every claim of the paper on a scenario that excites its mechanism, "
                    "against the ablation or rival that removes it, over noise seeds and "
                    "tunings; write claims.md/.json with a verdict per claim (supported, "
                    "refuted, not testable on the Aero 2), and power.md/.json: which weakened "
                    "controllers the default study and each scenario detect.")
    parser.add_argument("--out", type=Path, default=CLAIMS_OUT,
                        help=f"output folder (default: ./{CLAIMS_OUT})")
    parser.add_argument("--seeds", type=int, default=10,
                        help="noise seeds (and plant draws) per arm (default 10)")
    parser.add_argument("--tunings", type=int, default=3,
                        help="tunings per controller, optimiser seeds 1..N (default 3; 1: the "
                             "best tuning alone)")
    parser.add_argument("--claims", type=Path, help="claims file (default: the shipped one)")
    parser.add_argument("--weakenings", type=Path,
                        help="weakened controllers for the power (default: the shipped ones)")
    parser.add_argument("--no-power", dest="power", action="store_false",
                        help="skip the power table (the weakened controllers' runs)")
    parser.add_argument("--resume", action="store_true", help="run only the runs not yet in runs.csv")
    add_engine_options(parser)
    parser.set_defaults(handler=claims_command)


def claims_command(args: argparse.Namespace) -> int:
    """``python -m cosim claims``."""
    check_workers(args)
    if args.seeds < 2:
        raise ConfigError(f"--seeds {args.seeds}: must be >= 2 (an interval needs two runs)")
    if not 1 <= args.tunings <= 3:
        raise ConfigError(f"--tunings {args.tunings}: must be 1, 2 or 3 (the shipped tunings)")
    check_out_dir(args.out)
    from cosim.claims.study import run_claims

    return run_claims(args)
