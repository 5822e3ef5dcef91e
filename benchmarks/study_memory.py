"""Resident memory of a study's main process against the number of runs it has finished,
and of a worker's master against the runs it has done.

    python benchmarks/study_memory.py [--runs 10000] [--fmu-dir fmus] [--worker-runs 300]

The main process: ``python -m cosim study`` on a grid of ``--runs`` runs, through an engine
whose runs finish at once (every metric, no FMU: what the main process itself keeps per
run: its table, its outcomes, its tasks). The worker: one study worker's instances reset and
run ``--worker-runs`` times in this process (0.02 s runs of the undisturbed scenario).
Prints the RSS at every tenth of the runs and the growth per run between the first and
the last tenth. Asserts nothing.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import textwrap
from pathlib import Path

from cosim.report.metrics import METRIC_NAMES
from cosim.studies import study as study_module
from cosim.studies.results import ResultsTable
from cosim.studies.worker import RunOutcome


def resident_mb() -> float:
    """Resident set size of this process, MB (Linux)."""
    with open("/proc/self/statm", encoding="ascii") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


class InstantEngine:
    """Runs that finish at once, with every metric."""

    workers = 1

    def run(self, tasks):
        for count, task in enumerate(tasks):
            yield RunOutcome(task.run_id, task.values, "complete",
                             metrics={name: 0.1 * count for name in METRIC_NAMES},
                             wall_time=0.01, worker="host:1")

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        pass


def report(label: str, samples: list[tuple[int, float]]) -> None:
    print(label)
    for done, mb in samples:
        print(f"  {done:7d} runs  {mb:7.1f} MB")
    (first, a), (last, b) = samples[1], samples[-1]
    print(f"  growth {(b - a) * 1e3 / max(1, last - first):.2f} KB per run "
          f"(runs {first}..{last})")


def main_process(runs: int, fmu_dir: Path) -> None:
    from cosim.cli import main

    every = max(1, runs // 10)
    samples: list[tuple[int, float]] = []
    add = ResultsTable.add

    def measured_add(self, outcome, extra=None):
        add(self, outcome, extra)
        done = len(self._ids) if hasattr(self, "_ids") else len(self.rows)
        if done % every == 0:
            gc.collect()
            samples.append((done, resident_mb()))

    ResultsTable.add = measured_add
    study_module.make_engine = lambda *args: InstantEngine()
    text = textwrap.dedent(f"""
        name = "memory"
        scenario = "undisturbed"
        duration = 0.1
        plot_metrics = ["theta.iae"]
        [grid]
        "IPBSMC.lambda_theta" = {{ start = 1.0, stop = 8.0, num = {runs} }}
        """)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.toml"
        path.write_text(text)
        code = main(["study", str(path), "--out", str(Path(tmp) / "out"), "--fmu-dir",
                     str(fmu_dir), "--no-progress", "--no-plots"])
    if code:
        raise SystemExit(f"the study failed ({code})")
    report(f"study main process, {runs} runs (engine: instant)", samples)


def worker(runs: int, fmu_dir: Path) -> None:
    from cosim.master.system import load_system
    from cosim.scenarios.scenario import load_scenario
    from cosim.studies import worker as study_worker
    from cosim.studies.worker import FMUBlob, RunTask, run_task

    spec = load_system()
    blobs = tuple(FMUBlob.read(name, fmu_dir / f"{name}.fmu") for name in spec.components)
    scenario = load_scenario("undisturbed").with_changes(duration=0.02)
    every = max(1, runs // 10)
    samples = []
    try:
        for i in range(runs + 1):
            outcome = run_task((spec, blobs), RunTask(i, {}, scenario, None, "gauss-seidel"))
            if outcome.status != "complete":
                raise SystemExit(f"run {i} failed: {outcome.error}")
            if i % every == 0:
                gc.collect()
                samples.append((i, resident_mb()))
    finally:
        study_worker._close_workspace()
    report(f"study worker, {runs} runs of {scenario.duration} s (instances reset per run)",
           samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10000)
    parser.add_argument("--worker-runs", type=int, default=300)
    parser.add_argument("--fmu-dir", type=Path, default=Path("fmus"))
    args = parser.parse_args()
    from cosim.fmus.build import FMUS, build_fmu, is_current

    fmu_dir = args.fmu_dir.resolve()
    for name in FMUS:  # FMUs of the sources as they are (built when stale)
        if not is_current(fmu_dir / f"{name}.fmu", name):
            build_fmu(name, fmu_dir)
    main_process(args.runs, fmu_dir)
    if args.worker_runs:
        worker(args.worker_runs, fmu_dir)


if __name__ == "__main__":
    sys.exit(main())
