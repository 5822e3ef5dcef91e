"""The ``build`` command: build the project's FMUs."""
from __future__ import annotations

from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.fmus.build import DEFAULT_FMU_DIR, FMUS, build_all


def register(subparsers) -> None:
    """Add the ``build`` command."""
    parser = subparsers.add_parser(
        "build", help="build the FMUs",
        description=f"Build {', '.join(f'{n}.fmu' for n in FMUS)} with pythonfmu.")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(FMUS)})")
    parser.add_argument("--out", type=Path, default=DEFAULT_FMU_DIR,
                        help=f"output folder (default: ./{DEFAULT_FMU_DIR})")
    parser.set_defaults(handler=build_command)


def build_command(args) -> int:
    """``python -m cosim build``."""
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out}: a file, not a folder: the FMUs go into a folder")
    for name, path in build_all(args.out, tuple(args.names) or None).items():
        print(f"built {name}: {path}")
    return 0
