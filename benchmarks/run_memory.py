"""Peak memory of ``python -m cosim run`` against the simulated time: the steps stream to
results.csv as they are recorded, the metrics and the plots' points are summed and kept as
the run goes, so the peak RSS should not grow with the run's length.

    python benchmarks/run_memory.py [--durations 300 1200] [--scenario disturbed]

Each run is a process of its own (its peak RSS from ``getrusage``). Prints, per duration,
the peak RSS, the results.csv size and the run's own timing, then the ratio of the longest
run's peak to the shortest's. Asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from cosim.scenarios.scenario import resolve_scenario_path

MEASURE = """
import resource, sys
from cosim.cli import main
code = main(sys.argv[1:])
print("peak_rss_kib", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
sys.exit(code)
"""


def peak_rss(scenario: Path, duration: float, folder: Path) -> dict[str, float]:
    """Run ``scenario`` for ``duration`` s in a process of its own; its peak RSS (MiB) and files."""
    text = scenario.read_text()
    if "duration = " not in text:
        raise SystemExit(f"{scenario}: no 'duration = ' line to change")
    lines = [f"duration = {duration}" if line.startswith("duration = ") else line
             for line in text.splitlines()]
    path = folder / f"{scenario.stem}.toml"
    path.write_text("\n".join(lines) + "\n")
    out = folder / f"out_{duration:g}"
    proc = subprocess.run([sys.executable, "-c", MEASURE, "run", "--scenario", str(path),
                           "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"run of {duration:g} s failed ({proc.returncode}): {proc.stderr[-2000:]}")
    kib = next(int(line.split()[1]) for line in proc.stderr.splitlines()
               if line.startswith("peak_rss_kib"))
    summary = json.loads((out / scenario.stem / "metrics.json").read_text())
    return {"peak_MiB": kib / 1024, "csv_MiB": (out / scenario.stem / "results.csv").stat().st_size / 2**20,
            "stepping_s": summary["wall_time_s"], "writing_s": summary["write_time_s"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[300.0, 1200.0])
    parser.add_argument("--scenario", default="disturbed")
    args = parser.parse_args()
    scenario = resolve_scenario_path(args.scenario)
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for duration in args.durations:
            figures[duration] = f = peak_rss(scenario, duration, Path(tmp))
            print(f"{duration:7g} s simulated: peak RSS {f['peak_MiB']:6.1f} MiB, results.csv "
                  f"{f['csv_MiB']:6.1f} MiB, stepping {f['stepping_s']:.2f} s, writing "
                  f"{f['writing_s']:.2f} s", flush=True)
    low, high = min(figures), max(figures)
    print(f"peak RSS {high:g} s / {low:g} s: {figures[high]['peak_MiB'] / figures[low]['peak_MiB']:.3f}")


if __name__ == "__main__":
    main()
