"""Where a study's wall time goes, phase by phase, and how much of the workers' time is
stepping: the figure issue "studies at the stepping limit" is judged on.

    python benchmarks/study_efficiency.py [robustness_mc] [--workers 2] [--runs N]

Runs a shipped study (or a file) the way ``python -m cosim study`` does, in a temporary
folder, and prints: the preparation (the FMUs read, the noise calibrated), the engine's
start, the runs, the summary and plots; the sum over runs of the stepping (the
co-simulation loop alone) and of the time in the workers (reset, set-up, stepping,
metrics); and the efficiency, the stepping summed over runs divided by workers x the
whole wall time. Prints figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from cosim.fmus.build import build_all
from cosim.master.system import DEFAULT_SYSTEM
from cosim.studies.engine import make_engine
from cosim.studies.file import load_study
from cosim.studies.plan import check_runs
from cosim.studies.study import execute, finish_study, open_study, prepare


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", nargs="?", default="robustness_mc")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--runs", type=int, help="only the first N runs of the study")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)
    study = load_study(args.study)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp) / "fmus"
        build_all(fmu_dir)
        times = {}
        start = time.perf_counter()
        prepared = prepare(study.scenario, study.parameter_names, study.plot_metrics,
                           study.source, DEFAULT_SYSTEM, fmu_dir, controller=study.controller)
        check_runs(study.scenario, prepared.targets, study.runs(prepared.nominal), study.source,
                   models=not study.distributions)
        opened = open_study(study, prepared, Path(tmp) / "out", resume=False)
        tasks = opened.tasks()[:args.runs]
        times["prepare (FMUs read, noise calibrated)"] = time.perf_counter() - start
        mark = time.perf_counter()
        with make_engine(prepared.payload, args.workers, None) as engine:
            times["engine start"] = time.perf_counter() - mark
            mark = time.perf_counter()
            outcomes = execute(engine, tasks, opened.table, study.name, len(tasks), progress=False)
            times["runs"] = time.perf_counter() - mark
            mark = time.perf_counter()
        times["engine stop"] = time.perf_counter() - mark
        mark = time.perf_counter()
        finish_study(opened, plots=not args.no_plots)
        times["summary and plots"] = time.perf_counter() - mark
        wall = time.perf_counter() - start
    stepping = sum(o.stepping_time for o in outcomes)
    in_worker = sum(o.wall_time for o in outcomes)
    failed = sum(o.status != "complete" for o in outcomes)
    print(f"{study.name}: {len(outcomes)} runs ({failed} failed) on {args.workers} workers, "
          f"wall {wall:.2f} s")
    for phase, seconds in times.items():
        print(f"  {phase:40s} {seconds:7.2f} s")
    print(f"  stepping, summed over runs               {stepping:7.2f} s "
          f"({stepping / len(outcomes) * 1e3:.0f} ms a run)")
    print(f"  in the workers, summed over runs         {in_worker:7.2f} s "
          f"({(in_worker - stepping) / len(outcomes) * 1e3:.0f} ms a run besides stepping)")
    print(f"efficiency (stepping / (workers x wall)): {stepping / (args.workers * wall):.2f}; "
          f"of the runs' phase alone: {stepping / (args.workers * times['runs']):.2f}")


if __name__ == "__main__":
    main()
