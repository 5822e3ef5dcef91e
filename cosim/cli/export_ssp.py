"""The ``export-ssp`` command: write a scenario on the system as an SSP 1.0 package."""
from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.fmus.build import DEFAULT_FMU_DIR
from cosim.fmus.lookup import model_identifier
from cosim.master.system import DEFAULT_SYSTEM, load_system
from cosim.scenarios.scenario import load_scenario, shipped_scenarios


def register(subparsers) -> None:
    """Add the ``export-ssp`` command."""
    parser = subparsers.add_parser(
        "export-ssp", help="write the system and a scenario as an SSP 1.0 package",
        description="Write SystemStructure.ssd (components, connectors, connections, the "
                    "scenario's parameter values, the references as the controller's internal "
                    "sinusoids, a DefaultExperiment) and the FMUs into one .ssp file, for "
                    "libcosim, FMPy's fmpy.ssp and other SSP tools. A scenario with a "
                    "disturbance cannot be exported (an SSP has no signal source).")
    parser.add_argument("--scenario", default="undisturbed",
                        help=f"a shipped scenario name ({', '.join(shipped_scenarios())}) or a "
                             ".toml file (default: undisturbed)")
    parser.add_argument("--out", type=Path, required=True,
                        help="the .ssp file to write (an existing file is replaced only if it "
                             "is an SSP package, or with --force)")
    parser.add_argument("--force", action="store_true",
                        help="replace --out even if it is not an SSP package")
    parser.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                        help="where the project's FMUs are built and found "
                             f"(default: ./{DEFAULT_FMU_DIR})")
    parser.add_argument("--system", type=Path, default=DEFAULT_SYSTEM,
                        help="system file: components and connections (default: the paper's loop)")
    parser.set_defaults(handler=export_ssp_command)


def check_target(path: Path, force: bool) -> None:
    """Refuse, in one line, an ``--out`` that is a folder, or an existing file that is not
    an SSP package (a zip with SystemStructure.ssd) unless ``force``: the export replaces
    the file whole."""
    if path.is_dir():
        raise ConfigError(f"--out {path}: a folder; give the .ssp file to write "
                          f"(e.g. --out {path / 'system.ssp'})")
    if path.exists() and not force:
        try:
            with zipfile.ZipFile(path) as package:
                ssp = "SystemStructure.ssd" in package.namelist()
        except (zipfile.BadZipFile, OSError):
            ssp = False
        if not ssp:
            raise ConfigError(f"--out {path}: exists and is not an SSP package; the export "
                              f"would replace it: give another path, or --force")


def export_ssp_command(args: argparse.Namespace) -> int:
    """``python -m cosim export-ssp``."""
    check_target(args.out, args.force)
    from cosim.ssp.export import export_ssp

    spec = load_system(args.system)
    scenario = load_scenario(args.scenario).for_controller(
        model_identifier(spec.components[spec.controller], args.fmu_dir))
    path = export_ssp(scenario, spec, args.fmu_dir, args.out)
    print(f"wrote {path}: {scenario.name} on {', '.join(spec.order)}, "
          f"{scenario.duration:g} s at {scenario.step:g} s")
    return 0
