"""Throughput of the study engine: runs per second with 1 and 2 workers on the local spawn
pool and on a Dask LocalCluster, the scaling efficiency, and the per-run overhead against
the co-simulation time of one run.

    python benchmarks/study_scaling.py [--runs 60] [--duration 5]

Each configuration runs the same ``--runs`` runs (the disturbed scenario cut to
``--duration`` s, lambda_theta varied). Engine start-up (spawning, FMU transfer) is timed
apart from the runs. Prints figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.fmus.build import build_all
from cosim.master.system import DEFAULT_SYSTEM
from cosim.scenarios.scenario import load_scenario
from cosim.studies.engine import make_engine
from cosim.studies.study import execute, prepare


def measure(prepared, tasks, workers: int, dask: str | None) -> dict:
    """Start an engine, warm every worker, then time the runs."""
    start = time.perf_counter()
    with make_engine(prepared.payload, workers, dask) as engine:
        execute(engine, tasks[:workers * 2], None, "warm-up", workers * 2, progress=False)
        ready = time.perf_counter()
        outcomes = execute(engine, tasks, None, "runs", len(tasks), progress=False)
        elapsed = time.perf_counter() - ready
    stepping = statistics.mean(o.stepping_time for o in outcomes)
    in_worker = statistics.mean(o.wall_time for o in outcomes)
    return {"startup": ready - start, "elapsed": elapsed, "rate": len(tasks) / elapsed,
            "stepping": stepping, "in_worker": in_worker,
            "overhead": elapsed * workers / len(tasks) - stepping,
            "failed": sum(o.status != "complete" for o in outcomes)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=60)
    parser.add_argument("--duration", type=float, default=5.0, help="s of simulated time per run")
    args = parser.parse_args(argv)
    scenario = load_scenario("disturbed").with_changes(duration=args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        build_all(Path(tmp), ("Aero2Plant", "IPBSMC"))
        prepared = prepare(scenario, ["IPBSMC.lambda_theta"], (), Path("benchmark"),
                           DEFAULT_SYSTEM, Path(tmp))
        tasks = [prepared.task(i, {"IPBSMC.lambda_theta": 1.0 + 0.1 * i}) for i in range(args.runs)]
        rows = []
        for engine, dask in (("local pool", None), ("Dask LocalCluster", "local")):
            for workers in (1, 2):
                rows.append((engine, workers, measure(prepared, tasks, workers, dask)))
    print(f"{args.runs} runs of {args.duration:g} s simulated ({int(args.duration / scenario.step)} "
          f"steps) each; times in s unless stated")
    header = ("engine", "workers", "start-up", "runs/s", "efficiency", "stepping per run",
              "in worker per run", "overhead per run", "failed")
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    base = {}
    for engine, workers, r in rows:
        base.setdefault(engine, r["rate"])
        efficiency = r["rate"] / (workers * base[engine])
        print(" | ".join([engine, str(workers), f"{r['startup']:.2f}", f"{r['rate']:.2f}",
                          f"{efficiency:.0%}", f"{r['stepping']:.3f}", f"{r['in_worker']:.3f}",
                          f"{r['overhead'] * 1e3:.1f} ms", str(r["failed"])]))


if __name__ == "__main__":
    main()
