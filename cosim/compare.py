"""``python -m cosim compare``: every controller on the same scenarios, the same noise draws
and the same plant perturbations; a table of mean and spread over the runs, and overlay
plots.

Fairness, as implemented:

- the noise level of a scenario is calibrated once, on IPBSMC (the paper's controller),
  and the same standard deviation and the same seeds (1..N) are given to every controller;
- ``mismatch`` is the disturbed scenario on plants drawn as in the ``robustness_mc`` study
  (inertias, damping, thrust gains +-20 %), sample k with noise seed k, the same draws for
  every controller, whose model stays nominal;
- gains: ``default`` (each controller's defaults; IPBSMC's are the scenarios') or ``tuned``
  (``cosim/gains/<NAME>_tuned.toml``, each found by ``python -m cosim tune`` on the same
  objective with the same budget, ``cosim/studies/tune_<name>.toml``).
"""
from __future__ import annotations

import argparse
import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from .exceptions import ConfigError
from .metrics import rms
from .runner import run_scenario
from .scenario import Scenario, apply_gains, load_scenario
from .study import add_engine_options, check_workers, execute, prepare
from .study_engine import make_engine
from .study_file import load_study
from .system import load_system

CONTROLLERS = ("IPBSMC", "PID", "LQR", "SMC")
SCENARIOS = ("undisturbed", "disturbed", "mismatch")
EXTRA_SCENARIOS = ("realistic",)
"""Also available: the scenario the tuned gains were tuned on (aero2_hifi plant)."""
GAINS_DIR = Path(__file__).parent / "gains"
DEFAULT_COMPARE_OUT = Path("results") / "compare"
COLUMNS = (
    # (label, how to get it from a run's flat metrics)
    ("RMSE theta (rad)", lambda m: m["theta.rmse"]),
    ("RMSE psi (rad)", lambda m: m["psi.rmse"]),
    ("steady |e| theta (rad)", lambda m: m["theta.steady_state_band"]),
    ("steady |e| psi (rad)", lambda m: m["psi.steady_state_band"]),
    ("peak |V| (V)", lambda m: max(m["Vp.peak_abs"], m["Vy.peak_abs"])),
    ("effort (V^2 s)", lambda m: m["Vp.effort"] + m["Vy.effort"]),
    ("total variation (V)", lambda m: m["Vp.total_variation"] + m["Vy.total_variation"]),
    ("saturated fraction", lambda m: max(m["Vp.saturated_fraction"], m["Vy.saturated_fraction"])),
)


def gains_file(controller: str, gains: str) -> Path | None:
    """The shipped gains file of ``controller`` (None: its defaults)."""
    if gains == "default":
        return None
    path = GAINS_DIR / f"{controller}_{gains}.toml"
    if not path.is_file():
        raise ConfigError(f"--gains {gains}: no {path.name} in {GAINS_DIR}")
    return path


def base_scenario(name: str, duration: float | None) -> Scenario:
    """The scenario a comparison case starts from (``mismatch`` is ``disturbed``)."""
    scenario = load_scenario("disturbed" if name == "mismatch" else name)
    return scenario.with_changes(duration=duration) if duration else scenario


def calibrated(scenario: Scenario, system: Path, fmu_dir: Path) -> Scenario:
    """``scenario`` with its noise standard deviation fixed from an IPBSMC calibration run."""
    d = scenario.disturbance
    if not d.enabled or d.std is not None:
        return scenario
    calm = run_scenario(scenario.with_changes(disturbance=replace(d, enabled=False)),
                        load_system(system), fmu_dir, progress=False)
    std = (d.scale * rms(calm.columns["Vp"]), d.scale * rms(calm.columns["Vy"]))
    return scenario.with_changes(disturbance=replace(d, std=std))


def cases(name: str, seeds: int) -> tuple[list[str], list[dict[str, float]]]:
    """Parameter names and values of every run of case ``name`` (for ``mismatch`` the plant
    draws need the nominal values: they are added once the case is prepared)."""
    if name == "undisturbed":
        return [], [{}]
    seeded = [{"disturbance.seed": k} for k in range(1, seeds + 1)]
    if name in ("disturbed", "realistic"):
        return ["disturbance.seed"], seeded
    study = load_study("robustness_mc")
    return [d.name for d in study.distributions] + ["disturbance.seed"], seeded


def compare(args: argparse.Namespace) -> int:
    """Run every controller on every case; write compare.csv/.md and the plots."""
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    overlays: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    for case in args.scenarios:
        scenario = calibrated(base_scenario(case, args.duration), args.system, args.fmu_dir)
        names, runs = cases(case, args.seeds)
        for controller in args.controllers:
            own = scenario.for_controller(controller)
            path = gains_file(controller, args.gains)
            if path is not None:
                own = apply_gains(own, path)
            prepared = prepare(own, names, (), Path(f"compare {case}"), args.system,
                               args.fmu_dir, controller=controller)
            if case == "mismatch":
                draws = load_study("robustness_mc").with_count(args.seeds).runs(prepared.nominal)
                runs = [{**draw, **seed} for draw, seed in zip(draws, runs)]
            tasks = [prepared.task(i, values) for i, values in enumerate(runs)]
            with make_engine(prepared.payload, args.workers, args.dask) as engine:
                outcomes = execute(engine, tasks, None, f"{case} {controller}", len(tasks),
                                   progress=not args.no_progress)
            failed = [o for o in outcomes if o.status != "complete"]
            row = {"scenario": case, "controller": controller, "runs": len(outcomes),
                   "failed": len(failed)}
            for label, get in COLUMNS:
                values = np.array([get(o.metrics) for o in outcomes if o.status == "complete"])
                values = values[np.isfinite(values)]
                row[label] = (float(values.mean()), float(values.std())) if len(values) else (math.nan, math.nan)
            rows.append(row)
            if failed:
                print(f"warning: {case} {controller}: {len(failed)} runs failed: {failed[0].error}")
            first = tasks[0]
            result = run_scenario(first.scenario, prepared.spec, args.fmu_dir, progress=False)
            overlays.setdefault(case, {})[controller] = result.columns
    write_tables(rows, out)
    print(format_table(rows))
    if not args.no_plots:
        from .compare_plots import plot_overlays
        for case, by_controller in overlays.items():
            plot_overlays(case, by_controller, out)
    print(f"-> {out}")
    return 0


def _cell(value: tuple[float, float]) -> str:
    mean, std = value
    return "n/a" if not math.isfinite(mean) else f"{mean:.3g} ± {std:.2g}"


def format_table(rows: list[dict]) -> str:
    """A Markdown table: mean ± standard deviation over the runs of each case."""
    header = ["scenario", "controller", "runs", *(label for label, _ in COLUMNS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [row["scenario"], row["controller"],
                 f"{row['runs'] - row['failed']}/{row['runs']}",
                 *(_cell(row[label]) for label, _ in COLUMNS)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_tables(rows: list[dict], out: Path) -> None:
    """compare.csv (means and standard deviations as columns) and compare.md."""
    with (out / "compare.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scenario", "controller", "runs", "failed",
                         *(f"{label} {stat}" for label, _ in COLUMNS for stat in ("mean", "std"))])
        for row in rows:
            writer.writerow([row["scenario"], row["controller"], row["runs"], row["failed"],
                             *(repr(v) for label, _ in COLUMNS for v in row[label])])
    (out / "compare.md").write_text(format_table(rows) + "\n", encoding="utf-8")


def register(subparsers) -> None:
    """Add the ``compare`` command."""
    parser = subparsers.add_parser(
        "compare", help="compare IPBSMC with PID, LQR and SMC on identical conditions",
        description="Run every controller on the same scenarios, noise seeds and plant "
                    "perturbations; write a table and overlay plots.")
    parser.add_argument("--scenarios", nargs="+", choices=SCENARIOS + EXTRA_SCENARIOS,
                        default=list(SCENARIOS),
                        help="cases (default: %(default)s; 'realistic' is the tuning scenario)")
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    parser.add_argument("--seeds", type=int, default=10,
                        help="noise seeds (and plant draws of 'mismatch') per case (default 10)")
    parser.add_argument("--gains", choices=("default", "tuned"), default="tuned",
                        help="each controller's defaults, or the shipped tuned gains (default)")
    parser.add_argument("--duration", type=float, help="shorten every scenario to this many s")
    parser.add_argument("--out", type=Path, default=DEFAULT_COMPARE_OUT,
                        help=f"output folder (default ./{DEFAULT_COMPARE_OUT})")
    add_engine_options(parser)
    parser.set_defaults(handler=compare_command)


def compare_command(args: argparse.Namespace) -> int:
    """``python -m cosim compare``."""
    check_workers(args)
    if args.seeds < 1:
        raise ConfigError(f"--seeds {args.seeds}: must be >= 1")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: must be > 0")
    return compare(args)
