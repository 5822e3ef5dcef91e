"""The ``study`` command, and the engine options it shares with ``tune`` and ``compare``."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.defaults import STUDY_OUT
from cosim.exceptions import ConfigError
from cosim.fmus.build import DEFAULT_FMU_DIR
from cosim.master.results_file import ensure_writable_dir
from cosim.master.system import DEFAULT_SYSTEM
from cosim.studies.file import load_study, shipped_names


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``study`` and ``tune``."""
    parser.add_argument("--workers", type=int, help="processes (default: one per core)")
    parser.add_argument("--dask", nargs="?", const=True, default=None, metavar="ADDRESS",
                        help="run on a Dask cluster: a scheduler address, 'local' for a "
                             "LocalCluster, or nothing for the configured scheduler")
    parser.add_argument("--system", type=Path, default=DEFAULT_SYSTEM, help="system file")
    parser.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR, help="FMU folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def register(subparsers) -> None:
    """Add the ``study`` command."""
    parser = subparsers.add_parser(
        "study", help="run a parameter study (grid, Monte Carlo)",
        description="Run every run of a study file over the FMUs in parallel; write runs.csv "
                    "as runs finish, summary.json/.csv and plots.")
    parser.add_argument("file", help="study file (.toml) or shipped name: "
                                      + ", ".join(shipped_names("study")))
    parser.add_argument("--out", type=Path, help=f"output folder (default: ./{STUDY_OUT}/<name>)")
    parser.add_argument("--resume", action="store_true", help="run only the runs not yet in runs.csv")
    add_engine_options(parser)
    parser.set_defaults(handler=study_command)


def check_workers(args: argparse.Namespace) -> None:
    """A bad --workers, or a --dask that cannot work, is a user error, found before the
    command writes anything."""
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be >= 1")
    if args.dask is not None:
        from cosim.studies.engine import scheduler_address

        scheduler_address(None if args.dask is True else args.dask)


def check_out_dir(path: Path) -> Path:
    """``path`` made and shown to take files, before any run; else one line naming --out."""
    try:
        ensure_writable_dir(path)
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot write there: {exc.strerror or exc}") from None
    return path


def study_command(args: argparse.Namespace) -> int:
    """``python -m cosim study FILE``."""
    check_workers(args)
    study = load_study(args.file)
    out = check_out_dir(args.out or STUDY_OUT / study.name)
    if study.controllers or study.margins is not None:
        from cosim.studies.margin_run import run_studies

        return run_studies([study], out, args, nested=False)
    from cosim.studies.study import run_study

    return run_study(study, out, args)
