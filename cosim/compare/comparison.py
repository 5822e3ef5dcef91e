"""``python -m cosim compare``: every controller, with each of its tunings, on the same
scenarios, the same noise draws and the same plant perturbations; a table of mean and spread
over the runs and between the tunings (:mod:`.tables`), paired differences judged against
one encoder count after Holm's correction (:mod:`.paired`), and overlay plots.

Fairness, as implemented:

- the noise level of a case is calibrated once, on the system's own controller (IPBSMC, the
  paper's), whichever controller and tuning runs, and the same seeds (1..N) go to every
  controller and every tuning;
- ``mismatch`` is the disturbed scenario on N plants drawn with the distributions of the
  ``robustness_mc`` study (inertias, damping, thrust gains uniform within +-20 %, its seed),
  draw k with noise seed k, the same draws for every controller and tuning, whose model
  stays nominal;
- gains, tunings and variants as :mod:`cosim.scenarios.controllers` says (``default``, one
  set; ``tuned``, the tunings of optimiser seeds 1-3, or with ``--tunings 1`` only the best
  of them; the ablation ``IPBSMC_no_passivity``, with IPBSMC's tunings).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cosim.master.runner import run_scenario
from cosim.master.system import load_system
from cosim.scenarios.controllers import controller_scenario, tunings
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.studies.engine import make_engine
from cosim.studies.file import load_study
from cosim.studies.study import Prepared, calibrate_noise, execute, prepare
from cosim.studies.worker import RunOutcome, RunTask

from .paired import REAL, encoder_counts, paired_cells, write_paired
from .tables import Row, format_brief, summarize, write_tables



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


def compared_tunings(controller: str, gains: str, count: int) -> tuple[int | None, ...]:
    """The tunings ``compare`` runs: the first ``count`` of :func:`tunings`; one alone is
    the best tuning (None: ``<NAME>_tuned.toml``, or the defaults)."""
    return (None,) if count == 1 else tunings(controller, gains)[:count]


def tuning_label(tuning: int | None, gains: str) -> str:
    """How the tables name a tuning: ``seed<k>``, ``best`` or ``default``."""
    if tuning is not None:
        return f"seed{tuning}"
    return "default" if gains == "default" else "best"


@dataclass(frozen=True)
class Arm:
    """One controller with one tuning on one case, and its runs (run k at index k, the same
    run for every controller and tuning)."""

    tuning: int | None
    prepared: Prepared
    tasks: list[RunTask]


def plan_case(case: str, controller: str, args: argparse.Namespace,
              calm_rms: tuple[float, float] | None) -> list[Arm]:
    """The runs of one controller on one case, per tuning of :func:`compared_tunings`. The
    noise level ``calm_rms`` (calibrated once per case on the system's own controller,
    :func:`case_noise`), the seeds and the plant draws depend on neither the controller nor
    the tuning: run k has run id k in every arm."""
    base = base_scenario(case, args.duration)
    arms = []
    for tuning in compared_tunings(controller, args.gains, args.tunings):
        scenario, fmu = controller_scenario(base, controller, args.gains, tuning)
        prepared = prepare(scenario, case_parameters(case), (), Path(f"compare {case}"),
                           args.system, args.fmu_dir, controller=fmu, calibrate=False)
        prepared = replace(prepared, calm_rms=calm_rms)
        runs = case_values(case, args.seeds, prepared.nominal)
        arms.append(Arm(tuning, prepared, [prepared.task(k, values) for k, values in enumerate(runs)]))
    return arms


def case_noise(case: str, args: argparse.Namespace) -> tuple[float, float] | None:
    """The voltage statistic the noise of ``case`` scales (None: no noise to scale), from
    the case run undisturbed by the system's own controller with the scenario's gains."""
    return calibrate_noise(base_scenario(case, args.duration), load_system(args.system),
                           args.fmu_dir)


def run_controller(controller: str, arms: dict[str, list[Arm]],
                   args: argparse.Namespace) -> dict[str, dict[str, list[RunOutcome]]]:
    """Every run of every tuning of one controller on every case (``arms`` by case) through
    one engine, which its tunings and cases share (the same FMUs); the outcomes by case and
    tuning label, run k at index k."""
    tasks, where = [], []
    for case, case_arms in arms.items():
        for arm in case_arms:
            for k, task in enumerate(arm.tasks):
                tasks.append(replace(task, run_id=len(tasks)))  # unique within the engine
                where.append((case, tuning_label(arm.tuning, args.gains), k))
    payload = next(iter(arms.values()))[0].prepared.payload
    with make_engine(payload, args.workers, args.dask) as engine:
        outcomes = execute(engine, tasks, None, controller, len(tasks), progress=not args.no_progress)
    runs: dict[str, dict[str, list[RunOutcome]]] = {
        case: {tuning_label(arm.tuning, args.gains): [None] * len(arm.tasks) for arm in case_arms}
        for case, case_arms in arms.items()}
    for outcome in outcomes:
        case, label, k = where[outcome.run_id]
        runs[case][label][k] = outcome
    return runs


def overlay_columns(arms: list[Arm], controller: str, args: argparse.Namespace,
                    base: Scenario) -> dict[str, np.ndarray]:
    """One run in process for the overlay plots: the best tuning (the one ``--tunings 1``
    runs; its gains are the tunings' keys) on the first run's noise seed and plant draw, at
    the noise of the case."""
    first = arms[0].tasks[0]
    best, _ = controller_scenario(base, controller, args.gains)
    scenario = first.scenario.with_changes(controller_values=best.controller_values)
    if first.disturbance_std is not None:  # the run's own noise, not a new calibration
        scenario = scenario.with_changes(
            disturbance=replace(scenario.disturbance, std=first.disturbance_std))
    return run_scenario(scenario, arms[0].prepared.spec, args.fmu_dir, progress=False).columns


def compare(args: argparse.Namespace) -> int:
    """Plan every tuning of every controller on every case (the noise calibrated once per
    case) before any run; run each controller's runs through one engine; write the tables,
    the paired comparisons and the plots."""
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    plans = {}
    for case in args.scenarios:
        calm_rms = case_noise(case, args)
        plans[case] = {c: plan_case(case, c, args, calm_rms) for c in args.controllers}
    runs: dict[str, dict[str, dict[str, list[RunOutcome]]]] = {case: {} for case in args.scenarios}
    for controller in args.controllers:
        done = run_controller(controller, {case: plans[case][controller] for case in plans}, args)
        for case, by_tuning in done.items():
            runs[case][controller] = by_tuning
    rows: list[Row] = []
    cells = []
    reference = args.controllers[0]
    for case in args.scenarios:
        for controller in args.controllers:
            rows.append(summarize(case, controller, runs[case][controller]))
            failed = [o for outcomes in runs[case][controller].values() for o in outcomes
                      if o.status != "complete"]
            if failed:
                print(f"warning: {case} {controller}: {len(failed)} runs failed: {failed[0].error}")
        plant = base_scenario(case, args.duration).plant_parameters()
        cells += paired_cells(case, runs[case], reference,
                              encoder_counts(plant.counts_pitch, plant.counts_yaw))
    write_tables(rows, out)
    decisions = write_paired(cells, out) if cells else []
    print(format_brief(rows))
    print("(means over all runs of all tunings; ±: the standard deviation of the tunings' means, "
          "% of the mean; compare.md has every column with both spreads)")
    if cells:
        real = sum(d.outcome in REAL for d in decisions)
        print(f"{real} of {len(cells)} paired differences against {reference} are real (beyond one "
              f"encoder count for every pairing of tunings, Holm over the table): compare_paired.md")
    if not args.no_plots:
        from .plots import plot_overlays
        for case in args.scenarios:
            base = base_scenario(case, args.duration)
            plot_overlays(case, {c: overlay_columns(plans[case][c], c, args, base)
                                 for c in args.controllers}, out)
    print(f"-> {out}")
    return 0
