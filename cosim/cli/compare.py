"""The ``compare`` command."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import COMPARE_EXTRA_SCENARIOS, COMPARE_OUT, COMPARE_SCENARIOS
from cosim.scenarios.controllers import CONTROLLERS, GAINS, TUNING_SEEDS, VARIANTS
from cosim.exceptions import ConfigError

from .study import add_engine_options, check_out_dir, check_workers


def register(subparsers) -> None:
    """Add the ``compare`` command."""
    parser = subparsers.add_parser(
        "compare", help="compare IPBSMC with PID, LQR and SMC on identical conditions",
        description="Run every controller, with each of its shipped tunings, on the same "
                    "scenarios, noise seeds and plant perturbations; write a table, paired "
                    "differences against the first controller (Holm over the table) and "
                    "overlay plots.")
    parser.add_argument("--scenarios", nargs="+", choices=COMPARE_SCENARIOS + COMPARE_EXTRA_SCENARIOS,
                        default=list(COMPARE_SCENARIOS),
                        help="cases (default: %(default)s; also strong_disturbance, noise "
                             "comparable to gamma, and passivity, fast pitch while yawing)")
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS + tuple(VARIANTS),
                        default=list(CONTROLLERS),
                        help="controllers (default: %(default)s; also IPBSMC_no_passivity, "
                             "IPBSMC without its passivity term, for the ablation)")
    parser.add_argument("--seeds", type=int, default=10,
                        help="noise seeds (and plant draws of 'mismatch') per case (default 10)")
    parser.add_argument("--gains", choices=GAINS, default="tuned",
                        help="each controller's defaults, or the shipped tuned gains (default)")
    parser.add_argument("--tunings", type=int, default=len(TUNING_SEEDS), metavar="N",
                        help="with --gains tuned, run each controller with its first N shipped "
                             "tunings (optimiser seeds; default %(default)s: every one, and the "
                             "paired intervals include the tuner's spread); 1: only the best "
                             "tuning (quick, the noise seed's spread alone)")
    parser.add_argument("--duration", type=float, help="shorten every scenario to this many s")
    parser.add_argument("--out", type=Path, default=COMPARE_OUT,
                        help=f"output folder (default ./{COMPARE_OUT})")
    parser.add_argument("--resume", action="store_true",
                        help="run only the runs not yet in runs.csv (after an interruption)")
    add_engine_options(parser)
    parser.set_defaults(handler=compare_command)


def compare_command(args: argparse.Namespace) -> int:
    """``python -m cosim compare``."""
    check_workers(args)
    if args.seeds < 1:
        raise ConfigError(f"--seeds {args.seeds}: must be >= 1")
    if not 1 <= args.tunings <= len(TUNING_SEEDS):
        raise ConfigError(f"--tunings {args.tunings}: must be 1 to {len(TUNING_SEEDS)} "
                          f"(the shipped tunings)")
    repeated = sorted({c for c in args.controllers if args.controllers.count(c) > 1})
    if repeated:
        raise ConfigError(f"--controllers: {', '.join(repeated)} named more than once")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: must be > 0")
    check_out_dir(args.out)
    from cosim.compare.comparison import compare

    return compare(args)
