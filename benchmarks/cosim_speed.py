"""Speed of one scenario: FMU co-simulation of the default system (plant, estimator,
controller: native and Python step loops) and of the two FMUs alone (the direct system),
against the direct in-process simulation of the same ``fmu_src`` code (the two-FMU loop),
and the median cost of each FMU's calls.

    python benchmarks/cosim_speed.py [--scenario undisturbed] [--repeat 5]

Prints figures; asserts nothing (timings belong here, never in tests).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.fmus.build import build_all
from cosim.master.algorithms import GaussSeidel
from cosim.master.runner import run_scenario
from cosim.master.slave import FMUSlave
from cosim.master.system import DEFAULT_SYSTEM, DIRECT_SYSTEM, System, load_system
from cosim.scenarios.scenario import SIGNALS, load_scenario
from fmu_src.simulation import simulate_closed_loop


class TimedSlave:
    """Wrap a slave and time its step-loop calls (the master runs it unchanged)."""

    def __init__(self, slave: FMUSlave) -> None:
        self.slave = slave
        self.name, self.variables = slave.name, slave.variables
        self.step_times: list[float] = []
        self.call_times: list[float] = []
        self._start = 0.0

    def set_reals(self, vrs, values) -> None:
        self._start = time.perf_counter()
        self.slave.set_reals(vrs, values)

    def do_step(self, t: float, h: float) -> None:
        t0 = time.perf_counter()
        self.slave.do_step(t, h)
        self.step_times.append(time.perf_counter() - t0)

    def get_reals(self, vrs, values) -> None:
        self.slave.get_reals(vrs, values)
        if self.step_times:
            self.call_times.append(time.perf_counter() - self._start)


def per_step_costs(scenario, fmu_dir: Path) -> dict[str, float]:
    """Median wall time (us) of each slave's doStep and set+doStep+get over one run."""
    spec = load_system(DEFAULT_SYSTEM)
    slaves = {n: FMUSlave(fmu_dir / f"{r}.fmu", n) for n, r in spec.components.items()}
    slaves[spec.plant].set_start_values(scenario.plant_start_values())
    slaves[spec.controller].set_start_values(scenario.controller_start_values())
    slaves[spec.estimator].set_start_values(scenario.estimator_start_values())
    signals = scenario.signal_rows(None)
    System(spec, slaves, list(SIGNALS)).initialize(0.0, scenario.duration, signals(0, 1)[0].tolist())
    timed = {n: TimedSlave(s) for n, s in slaves.items()}
    system = System(spec, timed, list(SIGNALS))
    GaussSeidel("python").run(system, 0.0, scenario.step, scenario.steps, signals,
                              lambda k, t: None)
    for s in slaves.values():
        s.terminate()
    for s in slaves.values():
        s.free()
    out = {}
    for name, t in timed.items():
        out[f"{name} doStep"] = statistics.median(t.step_times) * 1e6
        out[f"{name} set+doStep+get"] = statistics.median(t.call_times) * 1e6
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="undisturbed")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp)
        build_all(fmu_dir)
        two_fmus = load_system(DIRECT_SYSTEM)
        alone = scenario.with_changes(estimator_values={})
        times = {"native": [], "python": [], "two FMUs": [], "direct": []}
        for _ in range(args.repeat):  # interleaved: every variant sees the same machine
            for loop in ("native", "python"):
                result = run_scenario(scenario, fmu_dir=fmu_dir, progress=False, loop=loop)
                times[loop].append(result.wall_time)
            result = run_scenario(alone, two_fmus, fmu_dir=fmu_dir, progress=False, loop="native")
            times["two FMUs"].append(result.wall_time)
            case = scenario.closed_loop_case()
            start = time.perf_counter()
            simulate_closed_loop(case)
            times["direct"].append(time.perf_counter() - start)
        costs = per_step_costs(scenario, fmu_dir)
    wall = {name: statistics.median(runs) for name, runs in times.items()}
    steps = scenario.steps
    direct = wall["direct"]
    print(f"scenario {scenario.name}: {scenario.duration:g} s at h = {scenario.step * 1e3:g} ms "
          f"({steps} steps), stepping only, median of {args.repeat}")
    labels = {"native": "3 FMUs (estimator), native", "python": "3 FMUs (estimator), Python",
              "two FMUs": "2 FMUs (no estimator), native", "direct": "direct in-process (fmu_src)"}
    # "direct" is the two-FMU loop in-process (the direct simulation has no estimator)
    for name, label in labels.items():
        print(f"  {label:28s}: {wall[name]:.3f} s  ({wall[name] / steps * 1e6:5.1f} us/step, "
              f"{wall[name] / direct:4.2f}x direct, {scenario.duration / wall[name]:4.0f}x real time)")
    print("  per-step medians over one Python-loop run (us):")
    for name, value in costs.items():
        print(f"    {name:32s} {value:6.1f}")
    fmu_work = sum(v for k, v in costs.items() if k.endswith("set+doStep+get"))
    print(f"  Python loop's own work per step : {max(wall['python'] / steps * 1e6 - fmu_work, 0):.1f} us "
          f"(its time per step minus the FMU calls it timed)")


if __name__ == "__main__":
    main()
