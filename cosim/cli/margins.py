"""The ``margins`` command: the robustness margins of every controller, from the shipped
margin studies (``cosim/studies/margins_*.toml``) or the ones given."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import MARGINS_OUT
from cosim.exceptions import ConfigError
from cosim.studies.file import load_study, shipped_names

from .study import add_engine_options, check_out_dir, check_workers

MARGIN_PREFIX = "margins_"


def register(subparsers) -> None:
    """Add the ``margins`` command."""
    shipped = [n for n in shipped_names("study") if n.startswith(MARGIN_PREFIX)]
    parser = subparsers.add_parser(
        "margins", help="robustness margins of every controller (margin studies)",
        description="Run margin studies (a [margins] table, a grid of one or two plant, "
                    "sensing or timing parameters, several controllers) on one set of "
                    "engines; write each controller's runs, the region plots and the table "
                    "of margins: the range of each parameter each controller tolerates.")
    parser.add_argument("files", nargs="*", metavar="FILE",
                        help="margin study files or shipped names (default: every shipped "
                             "one: " + ", ".join(shipped) + ")")
    parser.add_argument("--out", type=Path, default=MARGINS_OUT,
                        help=f"output folder (default: ./{MARGINS_OUT})")
    parser.add_argument("--resume", action="store_true", help="run only the runs not yet on disk")
    add_engine_options(parser)
    parser.set_defaults(handler=margins_command, shipped=shipped)


def margins_command(args: argparse.Namespace) -> int:
    """``python -m cosim margins [FILE ...]``."""
    check_workers(args)
    studies = [load_study(name) for name in (args.files or args.shipped)]
    for study in studies:
        if study.margins is None:
            raise ConfigError(f"{study.source}: not a margin study (it has no [margins] table)")
    names = [s.name for s in studies]
    if len(set(names)) != len(names):
        raise ConfigError(f"two margin studies are named {sorted(n for n in names if names.count(n) > 1)[0]!r}: "
                          f"their folders would collide (set 'name')")
    from cosim.studies.margin_run import run_studies

    return run_studies(studies, check_out_dir(args.out), args, nested=True)
