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
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cosim.master.runner import run_scenario
from cosim.master.system import load_system
from cosim.scenarios.controllers import controller_scenario, tunings
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.studies.engine import make_engine
from cosim.studies.file import load_study
from cosim.exceptions import StudyInterrupted
from cosim.studies.study import Prepared, RunBar, calibrate_noise, execute, prepare
from cosim.studies.worker import RunOutcome, RunTask

from .paired import REAL, encoder_counts, paired_cells, write_paired
from .runs import Label, extra_columns, open_runs, plan_fingerprint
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


def run_all(plans: dict[str, dict[str, list[Arm]]], args: argparse.Namespace
            ) -> tuple[dict[str, dict[str, dict[str, list[RunOutcome]]]] | None, int]:
    """Every run of the plan through one engine for every controller (a worker rebuilds its
    instances when it moves to the next controller's runs), each appended to runs.csv as it
    finishes (:mod:`.runs`); with
    ``--resume`` only those the table lacks. The outcomes by case, controller and tuning
    label, run k at index k, and 0; or None and the exit status (130 after Ctrl-C, 1 when
    the engine failed), with what finished on disk."""
    labels: dict[int, Label] = {}
    tasks: list[RunTask] = []  # controller by controller: each worker changes system rarely
    runs: dict[str, dict[str, dict[str, list[RunOutcome]]]] = {
        case: {c: {} for c in args.controllers} for case in args.scenarios}
    fingerprint_parts: list = [args.scenarios, args.controllers, args.seeds, args.gains,
                               args.tunings, args.duration]
    for system, controller in enumerate(args.controllers):
        for case in args.scenarios:
            for arm in plans[case][controller]:
                tuning = tuning_label(arm.tuning, args.gains)
                runs[case][controller][tuning] = [None] * len(arm.tasks)
                fingerprint_parts.append((case, controller, tuning, arm.prepared.fingerprint(),
                                          arm.prepared.calm_rms, [t.values for t in arm.tasks]))
                for k, task in enumerate(arm.tasks):
                    labels[len(labels)] = (case, controller, tuning, k)
                    tasks.append(replace(task, run_id=len(labels) - 1, system=system))
    table, outcomes = open_runs(args.out, labels, plan_fingerprint(fingerprint_parts), args.resume)
    done = set(outcomes)
    bar = RunBar("compare", len(labels), len(done), not args.no_progress)
    try:
        todo = [t for t in tasks if t.run_id not in done]
        if todo:
            first, *more = [plans[args.scenarios[0]][c][0].prepared.payload
                            for c in args.controllers]
            with make_engine(first, args.workers, args.dask, more) as engine:
                for outcome in execute(engine, todo, table, "compare", len(labels), bar=bar,
                                       extra_of=lambda o: extra_columns(labels[o.run_id])):
                    outcomes[outcome.run_id] = outcome
    except (KeyboardInterrupt, StudyInterrupted) as exc:
        print(f"error: {'interrupted' if isinstance(exc, KeyboardInterrupt) else exc}; "
              f"{len(table.done_ids())} of {len(labels)} runs are in {table.path}: run again "
              f"with --resume for the rest", file=sys.stderr)
        return None, 130 if isinstance(exc, KeyboardInterrupt) else 1
    finally:
        bar.close()
        table.close()
    for run_id, (case, controller, tuning, k) in labels.items():
        runs[case][controller][tuning][k] = outcomes[run_id]
    return runs, 0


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
    runs, status = run_all(plans, args)
    if runs is None:
        return status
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
