"""The ``export-ssp`` command: write a scenario on the system as an SSP 1.0 package."""
from __future__ import annotations

import argparse
from pathlib import Path

from cosim.fmus.build import DEFAULT_FMU_DIR
from cosim.fmus.lookup import model_identifier
from cosim.master.system import DEFAULT_SYSTEM, load_system
from cosim.scenarios.scenario import load_scenario, shipped_scenarios
from cosim.ssp.export import export_ssp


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
    parser.add_argument("--out", type=Path, required=True, help="the .ssp file to write")
    parser.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                        help="where the project's FMUs are built and found "
                             f"(default: ./{DEFAULT_FMU_DIR})")
    parser.add_argument("--system", type=Path, default=DEFAULT_SYSTEM,
                        help="system file: components and connections (default: the paper's loop)")
    parser.set_defaults(handler=export_ssp_command)


def export_ssp_command(args: argparse.Namespace) -> int:
    """``python -m cosim export-ssp``."""
    spec = load_system(args.system)
    scenario = load_scenario(args.scenario).for_controller(
        model_identifier(spec.components[spec.controller], args.fmu_dir))
    path = export_ssp(scenario, spec, args.fmu_dir, args.out)
    print(f"wrote {path}: {scenario.name} on {', '.join(spec.order)}, "
          f"{scenario.duration:g} s at {scenario.step:g} s")
    return 0
