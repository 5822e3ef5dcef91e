"""The ``replay`` command: the twin against a log, open loop with the log's voltages and
closed loop with the log's scenario and controller (cosim/logs/replay.py, docs/twin.md)."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from cosim.defaults import REPLAY_OUT
from cosim.exceptions import ConfigError
from cosim.fmus.build import DEFAULT_FMU_DIR
from cosim.logs.replay import RESTART_EVERY
from cosim.scenarios.controllers import CONTROLLERS

from .study import check_out_dir


def register(subparsers) -> None:
    """Add the ``replay`` command."""
    parser = subparsers.add_parser(
        "replay", help="the twin against a log: open loop with its voltages, and closed loop",
        description="Drive the twin open loop with a log's voltages from the log's initial "
                    "state (free, and restarted from the log every --restart-every s) and "
                    "compare its encoders with the log's: RMS and largest difference per "
                    "axis, the difference's spectrum; and co-simulate the log's scenario and "
                    "controller with the twin as the plant (a log of run --log carries them; "
                    "a lab's needs --scenario). Writes replay.json, twin.toml, the twin's "
                    "runs as logs and plots.")
    parser.add_argument("log", type=Path, help="the log (docs/twin.md): a lab's, or run --log's")
    parser.add_argument("--plant-set",
                        help="the twin: a shipped parameter set or a .toml file, e.g. the "
                             "identified.toml of identify (default: the plant of a log the "
                             "project simulated, else aero2_hifi)")
    parser.add_argument("--out", type=Path,
                        help=f"output folder (default: ./{REPLAY_OUT}/<log name>)")
    parser.add_argument("--restart-every", type=float, default=RESTART_EVERY, metavar="S",
                        help=f"s between the restarts of the restarted open-loop run (default "
                             f"{RESTART_EVERY:g})")
    parser.add_argument("--scenario",
                        help="the scenario of the log's closed loop, a shipped name or a .toml "
                             "file (default: the one a log of run --log carries; a lab's log "
                             "without it is replayed open loop only)")
    parser.add_argument("--gains", type=Path,
                        help="gains file over the scenario's ([controller] and [plant] values)")
    parser.add_argument("--controller", choices=CONTROLLERS,
                        help="the log's controller (default: the log's, else the scenario's)")
    parser.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                        help=f"where the FMUs are built and found (default: ./{DEFAULT_FMU_DIR})")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.set_defaults(handler=replay_command)


def replay_command(args: argparse.Namespace) -> int:
    """``python -m cosim replay LOG``."""
    if not (math.isfinite(args.restart_every) and args.restart_every > 0):
        raise ConfigError(f"--restart-every {args.restart_every}: must be finite and > 0 s")
    from cosim.logs.format import read_log
    from cosim.logs.provenance import run_record
    from cosim.logs.replay import replay, twin_of

    log = read_log(args.log)
    record = run_record(log.metadata, log.path)
    params, label = twin_of(record, args.plant_set)
    out = check_out_dir(args.out or REPLAY_OUT / log.path.stem)
    summary = replay(log, record, params, label, out, args.fmu_dir, args.restart_every,
                     args.scenario, args.gains, args.controller, plots=not args.no_plots)
    print(table(summary))
    if summary["closed_loop"] is None:
        print("closed loop: not replayed (the log does not say its scenario: give --scenario)")
    print(f"-> {out}")
    return 0


def table(summary: dict) -> str:
    """The replay's figures, one run per line."""
    lines = [f"replay of {summary['log']} ({summary['samples']} samples, "
             f"{summary['duration_s']:.3g} s) on the twin {summary['twin']}",
             f"{'twin - recorded':38s} {'theta rms / max (rad)':>24s} {'psi rms / max (rad)':>24s}"]
    names = {"open_loop": "open loop, free",
             "open_loop_restarted": f"open loop, restarted every {summary['restart_every_s']:g} s"}
    if summary["closed_loop"] is not None:
        loop = summary["closed_loop"]
        names["closed_loop"] = f"closed loop ({loop['scenario']}, {loop['controller']})"
    for run, name in names.items():
        cells = []
        for axis in ("theta", "psi"):
            f = summary["runs"][run][axis]
            counts = f" ({f['rms_counts']:.2g} ct)" if f["rms_counts"] is not None else ""
            cells.append(f"{f['rms_rad']:.3g} / {f['max_rad']:.3g}{counts}")
        lines.append(f"{name:38s} {cells[0]:>24s} {cells[1]:>24s}")
    lines.append("(ct: the RMS in encoder counts)")
    return "\n".join(lines)
