"""The ``linear`` command: the sampled closed loop of a scenario linearised about its
operating point; each axis' margins and crossover, the closed loop's eigenvalues, Bode and
Nyquist plots (docs/linear.md)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from cosim.defaults import LINEAR_OUT
from cosim.exceptions import ConfigError
from cosim.master.results_file import replace_atomically
from cosim.scenarios.controllers import CONTROLLERS, VARIANTS, controller_scenario
from cosim.scenarios.scenario import apply_gains, load_scenario, shipped_scenarios

from .study import check_out_dir


def register(subparsers) -> None:
    """Add the ``linear`` command."""
    names = ", ".join([*CONTROLLERS, *VARIANTS])
    parser = subparsers.add_parser(
        "linear", help="linear analysis of the sampled loop: margins, eigenvalues, Bode, Nyquist",
        description="Linearise the scenario's closed loop (plant with its rotor lag and "
                    "sensing, estimator, law) about its operating point, the references at "
                    "rest at their offsets; write each axis' gain, phase and delay margins "
                    "and crossover, the discrete closed loop's eigenvalues (linear.json), "
                    "bode.png and nyquist.png, and print a table.")
    parser.add_argument("--scenario", required=True,
                        help=f"a shipped scenario name ({', '.join(shipped_scenarios())}) "
                             "or a .toml file")
    parser.add_argument("--controller", default="IPBSMC",
                        help=f"the law: {names} (default IPBSMC; the scenario's [controller] "
                             "gains apply only to the controller they are for; see --gains)")
    parser.add_argument("--gains", type=Path,
                        help="gains file ([controller] and [plant] values over the scenario's)")
    parser.add_argument("--levant-amplitude", type=float, default=1.0, metavar="COUNTS",
                        help="error amplitude, in encoder counts, of the secant gains that "
                             "stand for Levant's differentiator (default 1; 0: its plain "
                             "Jacobian, the discrete sliding mode)")
    parser.add_argument("--out", type=Path,
                        help=f"output folder (default: ./{LINEAR_OUT}/<scenario>)")
    parser.set_defaults(handler=linear_command)


def linear_command(args: argparse.Namespace) -> int:
    """``python -m cosim linear --scenario NAME``."""
    # Here, not at the top: python-control, scipy.optimize and matplotlib take about 2 s to
    # import, which every other command (and --help) would pay for nothing.
    from cosim.analysis.plots import bode_figure, nyquist_figure
    from cosim.analysis.summary import analyse, report, table

    if args.controller not in CONTROLLERS and args.controller not in VARIANTS:
        raise ConfigError(f"--controller {args.controller!r}: the linear analysis knows "
                          f"{', '.join([*CONTROLLERS, *VARIANTS])}")
    scenario, fmu = controller_scenario(load_scenario(args.scenario), args.controller, "default")
    if args.gains is not None:
        scenario = apply_gains(scenario, args.gains)
    out = check_out_dir(args.out or LINEAR_OUT / scenario.name)
    analysis = analyse(scenario, fmu, args.levant_amplitude, label=args.controller)
    text = json.dumps(report(analysis), indent=2) + "\n"
    replace_atomically(out / "linear.json", lambda handle: handle.write(text))
    title = f"{scenario.name}, {args.controller}"
    bode_figure(analysis.responses, analysis.margins, title, out / "bode.png")
    nyquist_figure(analysis.loops, analysis.omega, title, out / "nyquist.png")
    print(table(analysis))
    print(f"-> {out}")
    return 0
