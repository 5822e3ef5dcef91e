"""``python -m cosim compare``: every controller on the same scenarios, the same noise draws
and the same plant perturbations; a table of mean and spread over the runs, and overlay
plots.

Fairness, as implemented:

- the noise level of a scenario is calibrated on the system's own controller (IPBSMC, the
  paper's), whichever controller runs, and the same seeds (1..N) go to every controller;
- ``mismatch`` is the disturbed scenario on N plants drawn with the distributions of the
  ``robustness_mc`` study (inertias, damping, thrust gains uniform within +-20 %, its seed),
  draw k with noise seed k, the same draws for every controller, whose model stays nominal;
- gains and variants as :mod:`cosim.scenarios.controllers` says (``default`` or ``tuned``;
  the ablation ``IPBSMC_no_passivity``).
"""
from __future__ import annotations

import argparse
import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from cosim.master.runner import run_scenario
from cosim.scenarios.controllers import controller_scenario
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.studies.engine import make_engine
from cosim.studies.file import load_study
from cosim.studies.study import Prepared, execute, prepare
from cosim.studies.worker import RunOutcome, RunTask

from .paired import compare_paired, encoder_counts, format_paired

SCENARIOS = ("undisturbed", "disturbed", "mismatch")
EXTRA_SCENARIOS = ("strong_disturbance", "passivity")
"""Also available: the lab case whose noise is comparable to gamma, and the one where the
passivity term acts most (fast pitch while yawing)."""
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


def base_scenario(name: str, duration: float | None) -> Scenario:
    """The scenario a comparison case starts from (``mismatch`` is ``disturbed``); shortened
    to ``duration``, with the steady-state window moved to its second half if it would be
    empty."""
    scenario = load_scenario("disturbed" if name == "mismatch" else name)
    if not duration:
        return scenario
    metrics = scenario.metrics
    if metrics.steady_state_from >= duration:
        metrics = replace(metrics, steady_state_from=duration / 2)
    return scenario.with_changes(duration=duration, metrics=metrics)


CASE_NOISE = {"undisturbed": False, "disturbed": True, "mismatch": True,
              "strong_disturbance": True, "passivity": True}


def case_parameters(case: str) -> list[str]:
    """What varies between the runs of ``case``: the noise seed, and for ``mismatch`` the
    plant parameters of the robustness_mc study."""
    plant = load_study("robustness_mc").drawn_names if case == "mismatch" else []
    return plant + (["disturbance.seed"] if CASE_NOISE[case] else [])


def case_values(case: str, seeds: int, nominal: dict[str, float]) -> list[dict[str, float]]:
    """Every run of ``case``: noise seeds 1..N, and for ``mismatch`` N plants drawn with
    robustness_mc's distributions and seed (draw k with noise seed k)."""
    if not CASE_NOISE[case]:
        return [{}]
    seeded = [{"disturbance.seed": k} for k in range(1, seeds + 1)]
    if case != "mismatch":
        return seeded
    draws = load_study("robustness_mc").with_count(seeds).runs(nominal)
    return [{**draw, **seed} for draw, seed in zip(draws, seeded)]


def plan_case(case: str, controller: str, args: argparse.Namespace) -> tuple[Prepared, list[RunTask]]:
    """The runs of one controller on one case. The noise level (calibrated on the system's
    own controller), the seeds and the plant draws do not depend on ``controller``."""
    base = base_scenario(case, args.duration)
    scenario, fmu = controller_scenario(base, controller, args.gains)
    prepared = prepare(scenario, case_parameters(case), (), Path(f"compare {case}"), args.system,
                       args.fmu_dir, controller=fmu, noise_scenario=base)
    runs = case_values(case, args.seeds, prepared.nominal)
    return prepared, [prepared.task(i, values) for i, values in enumerate(runs)]


def summarize_case(outcomes: list[RunOutcome]) -> dict[str, tuple[float, float]]:
    """Mean and sample standard deviation (ddof 1; 0 for one run) of every column over the
    complete runs; a run with a non-finite value in a column makes that column n/a."""
    complete = [o for o in outcomes if o.status == "complete"]
    cells = {}
    for label, get in COLUMNS:
        values = np.array([get(o.metrics) for o in complete])
        if not len(values) or not np.all(np.isfinite(values)):
            cells[label] = (math.nan, math.nan)
        else:
            cells[label] = (float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0)
    return cells


def compare(args: argparse.Namespace) -> int:
    """Run every controller on every case; write compare.csv/.md and the plots."""
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    paired = []
    overlays: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    for case in args.scenarios:
        by_controller: dict[str, list[RunOutcome]] = {}
        for controller in args.controllers:
            prepared, tasks = plan_case(case, controller, args)
            with make_engine(prepared.payload, args.workers, args.dask) as engine:
                outcomes = execute(engine, tasks, None, f"{case} {controller}", len(tasks),
                                   progress=not args.no_progress)
            failed = [o for o in outcomes if o.status != "complete"]
            if failed:
                print(f"warning: {case} {controller}: {len(failed)} runs failed: {failed[0].error}")
            rows.append({"scenario": case, "controller": controller, "runs": len(outcomes),
                         "failed": len(failed), **summarize_case(outcomes)})
            by_controller[controller] = outcomes
            first = tasks[0]
            scenario = first.scenario
            if first.disturbance_std is not None:  # the run's own noise, not a new calibration
                scenario = scenario.with_changes(
                    disturbance=replace(scenario.disturbance, std=first.disturbance_std))
            result = run_scenario(scenario, prepared.spec, args.fmu_dir, progress=False)
            overlays.setdefault(case, {})[controller] = result.columns
        plant = base_scenario(case, args.duration).plant_parameters()
        counts = encoder_counts(plant.counts_pitch, plant.counts_yaw)
        reference, *others = args.controllers
        paired += [(case, other, reference, compare_paired(by_controller[other],
                                                           by_controller[reference], counts))
                   for other in others]
    write_tables(rows, out)
    if paired:
        (out / "compare_paired.md").write_text(format_paired(paired) + "\n", encoding="utf-8")
    print(format_brief(rows))
    print("(means over the runs; compare.md has every column with its standard deviation"
          + (f", compare_paired.md each controller against {args.controllers[0]} run by run"
             if paired else "") + ")")
    if not args.no_plots:
        from .plots import plot_overlays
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


BRIEF = (("steady θ", "steady |e| theta (rad)"), ("steady ψ", "steady |e| psi (rad)"),
         ("RMSE θ", "RMSE theta (rad)"), ("RMSE ψ", "RMSE psi (rad)"),
         ("peak V", "peak |V| (V)"), ("TV (V)", "total variation (V)"),
         ("sat", "saturated fraction"))
"""The columns the terminal table shows (short label, column), means only: it fits 100
columns; compare.md has every column with its spread."""


def format_brief(rows: list[dict]) -> str:
    """A plain-text table of the means of :data:`BRIEF`, for the terminal."""
    header = ["case", "controller", "runs", *(label for label, _ in BRIEF)]
    lines = [header]
    for row in rows:
        lines.append([row["scenario"], row["controller"], f"{row['runs'] - row['failed']}/{row['runs']}",
                      *(_mean(row[column]) for _, column in BRIEF)])
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip()
                     for line in lines)


def _mean(value: tuple[float, float]) -> str:
    return "n/a" if not math.isfinite(value[0]) else f"{value[0]:.3g}"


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


