"""Instructions per step, counted by valgrind, where wall time on a shared VM drifts by
+-30-50 %: the default system through FMI (plant, estimator and IPBSMC FMUs, native loop)
and the direct in-process simulation of the same ``fmu_src`` code (the two-FMU loop).

    python benchmarks/step_instructions.py [--scenario undisturbed] [--seconds 4]

Each figure is (Ir(2 s + seconds) - Ir(2 s)) / steps (repeated runs agree to about 3k): two whole runs that differ only in
their length, so start-up, building and loading the FMUs and the set-up of the recording
cancel; the recording's per-chunk work stays in (it is part of a run). Instruction counts
follow the work done, not the machine's load: compare two versions of the code with this
script, and confirm with ``benchmarks/cosim_speed.py`` when the machine is quiet. Needs
valgrind (Debian: ``apt install valgrind``). Prints figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

WARM_UP_S = 2.0
"""Length of the shorter run, s: enough for every cache and specialisation to settle."""


def _child(variant: str, scenario_name: str, seconds: float, fmu_dir: Path) -> None:
    from cosim.master.runner import run_scenario
    from cosim.scenarios.scenario import load_scenario
    from fmu_src.simulation import simulate_closed_loop

    scenario = load_scenario(scenario_name).with_changes(duration=seconds)
    if variant == "fmi":
        run_scenario(scenario, fmu_dir=fmu_dir, progress=False, loop="native", keep_columns=False)
    else:
        simulate_closed_loop(scenario.closed_loop_case())


def instructions(variant: str, scenario: str, seconds: float, fmu_dir: Path) -> int:
    """Instructions valgrind counts in one whole run of ``seconds`` s."""
    command = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
               sys.executable, __file__, "--child", variant, "--scenario", scenario,
               "--seconds", repr(seconds), "--fmu-dir", str(fmu_dir)]
    # The same dictionaries in both runs, and no BLAS threads: valgrind runs every thread,
    # and an idle OpenBLAS worker spins (its count varied by 10 % between runs).
    env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    found = re.search(r"Collected\s*:\s*(\d+)", done.stderr)
    if done.returncode != 0 or not found:
        raise SystemExit(f"valgrind run failed ({variant}, {seconds} s): "
                         f"{done.stderr.strip().splitlines()[-1:]}")
    return int(found.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="undisturbed")
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="simulated seconds between the two runs (default 4)")
    parser.add_argument("--child", choices=("fmi", "direct"), help=argparse.SUPPRESS)
    parser.add_argument("--fmu-dir", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.child, args.scenario, args.seconds, args.fmu_dir)
        return
    if shutil.which("valgrind") is None:
        raise SystemExit("step_instructions: valgrind not found (Debian: apt install valgrind)")
    from cosim.fmus.build import build_all
    from cosim.scenarios.scenario import load_scenario

    step = load_scenario(args.scenario).step
    steps = round(args.seconds / step)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp)
        build_all(fmu_dir)
        print(f"scenario {args.scenario}: instructions per step at h = {step * 1e3:g} ms, "
              f"the difference of a {WARM_UP_S:g} s and a {WARM_UP_S + args.seconds:g} s run")
        labels = {"fmi": "3 FMUs (estimator), native loop", "direct": "direct in-process (fmu_src)"}
        for variant, label in labels.items():
            # A first run writes what Python caches on disk (bytecode), so that the two
            # counted runs start alike.
            instructions(variant, args.scenario, WARM_UP_S, fmu_dir)
            short = instructions(variant, args.scenario, WARM_UP_S, fmu_dir)
            long = instructions(variant, args.scenario, WARM_UP_S + args.seconds, fmu_dir)
            print(f"  {label:34s}: {(long - short) / steps:9,.0f}")


if __name__ == "__main__":
    main()
