"""Wall time of one scenario in ``python -m cosim``'s master and in other FMI tools.

    python benchmarks/peers.py [--scenario undisturbed] [--repeat 3] [--duration S] [--fmu-dir DIR]

On the same FMUs and scenario: the project's master (:func:`cosim.master.runner.run_scenario`, with
its native and its Python step loop),
the direct in-process simulation of the same ``fmu_src`` code
(:func:`fmu_src.simulation.simulate_closed_loop`), libcosim (libcosimpy) on the exported
``.ssp``, ``fmpy.ssp.simulate_ssp`` on it, and a container FMU of the two FMUs
(fmu-manipulation-toolbox, sequential mode) under ``fmpy.simulate_fmu``. "whole run" is
the call from files to results (loading, extracting, instantiating, initialising, stepping,
recording); "stepping" the stepping loop alone, where the tool lets it be timed apart.
Medians of ``--repeat`` runs. Prints figures; asserts nothing (timings belong here, never
in tests).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.master.runner import run_scenario
from cosim.master.system import DIRECT_SYSTEM, load_system
from cosim.scenarios.scenario import Scenario, load_scenario
from cosim.ssp.container import export_container
from cosim.ssp.export import export_ssp, exportable
from fmu_src.simulation import simulate_closed_loop

Timing = tuple[float, float | None]
"""(whole run, stepping alone or None), seconds."""
_KEEP_ALIVE: list = []
"""libcosim executions and FMPy instances: pythonfmu libraries are never freed while other
pythonfmu instances live (docs/native-tools.md); they go with the process."""


def time_master(scenario: Scenario, fmu_dir: Path, loop: str, algorithm: str) -> Timing:
    """``python -m cosim``'s master with its ``loop`` (native or python) and ``algorithm``."""
    start = time.perf_counter()
    result = run_scenario(scenario, load_system(DIRECT_SYSTEM), fmu_dir=fmu_dir, progress=False,
                          algorithm=algorithm, loop=loop)
    if result.loop != loop:
        raise RuntimeError(f"asked for the {loop} loop, ran the {result.loop} loop")
    whole = time.perf_counter() - start
    if not result.complete:
        raise RuntimeError(f"master run failed: {result.error}")
    return whole, result.wall_time


def time_direct(scenario: Scenario) -> Timing:
    """The same closed loop on ``fmu_src`` directly, no FMI."""
    case = scenario.closed_loop_case()
    start = time.perf_counter()
    simulate_closed_loop(case)
    elapsed = time.perf_counter() - start
    return elapsed, elapsed


def time_libcosim(scenario: Scenario, ssp: Path) -> Timing:
    """libcosim on the ``.ssp``: its fixed step from the osp annotation, a time-series
    observer on the plant outputs and the voltages."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    start = time.perf_counter()
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_time_series(buffer_size=scenario.steps + 1)
    execution.add_observer(observer)
    _KEEP_ALIVE.append((execution, observer))
    for name, variables in (("Aero2Plant", ("theta", "psi", "theta_dot", "psi_dot")),
                            ("IPBSMC", ("Vp", "Vy"))):
        index = execution.slave_index_from_instance_name(name)
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        for var in variables:
            observer.start_time_series(index, refs[var], CosimVariableType.REAL)
    stepping = time.perf_counter()
    if not execution.simulate_until(round(scenario.duration * 1e9)):
        raise RuntimeError("libcosim run failed")
    end = time.perf_counter()
    return end - start, end - stepping


def time_fmpy_ssp(scenario: Scenario, ssp: Path) -> Timing:
    """``fmpy.ssp.simulate_ssp`` with the SSD's bindings passed as its ``parameter_set``."""
    from fmpy.ssp.simulation import simulate_ssp

    from cosim.ssp.export import fmpy_parameter_set

    start = time.perf_counter()
    simulate_ssp(str(ssp), stop_time=scenario.duration, step_size=scenario.step,
                 parameter_set=fmpy_parameter_set(ssp))
    return time.perf_counter() - start, None


def time_container(scenario: Scenario, container: Path, work: Path) -> Timing:
    """The container FMU under ``fmpy.simulate_fmu`` (extracted and instantiated here so
    that the instance can outlive the run)."""
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave

    start = time.perf_counter()
    unzip_dir = Path(tempfile.mkdtemp(dir=work))
    md = read_model_description(str(container))
    extract(str(container), str(unzip_dir))
    instance = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName="loop")
    instance.instantiate()
    _KEEP_ALIVE.append(instance)
    simulate_fmu(str(unzip_dir), stop_time=scenario.duration, output_interval=scenario.step,
                 model_description=md, fmu_instance=instance)
    return time.perf_counter() - start, None


def _median(values: list[float | None]) -> float | None:
    return None if values[0] is None else statistics.median(values)


def table(scenario: Scenario, timings: dict[str, tuple[str, list[Timing]]]) -> str:
    """The Markdown table of the median timings."""
    direct = statistics.median(w for w, _ in timings["direct in-process (fmu_src)"][1])
    header = ("| tool | scheme | whole run (s) | stepping (s) | whole / direct | "
              "stepping / direct | real-time factor (whole) |")
    lines = [header, "|---|---|---|---|---|---|---|"]
    for label, (scheme, runs) in timings.items():
        whole = statistics.median(w for w, _ in runs)
        stepping = _median([s for _, s in runs])
        lines.append(
            f"| {label} | {scheme} | {whole:.3f} | "
            f"{'-' if stepping is None else f'{stepping:.3f}'} | {whole / direct:.1f} | "
            f"{'-' if stepping is None else f'{stepping / direct:.1f}'} | "
            f"{scenario.duration / whole:.0f}x |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="verify_undisturbed")
    parser.add_argument("--repeat", type=int, default=3, help="runs per tool (median)")
    parser.add_argument("--duration", type=float,
                        help="simulated time, s (default: the scenario's)")
    parser.add_argument("--fmu-dir", type=Path,
                        help="built FMUs to use (default: built into a temporary folder)")
    args = parser.parse_args(argv)
    # The paper's two FMUs alone, as every tool runs them (fmpy.ssp cannot set the
    # estimator's String method).
    scenario = load_scenario(args.scenario).with_changes(estimator_values={})
    if args.duration is not None:
        scenario = scenario.with_changes(duration=args.duration)
    try:
        exportable(scenario)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="peers_") as tmp:
        work = Path(tmp)
        fmu_dir = args.fmu_dir or work / "fmus"
        spec = load_system(DIRECT_SYSTEM)
        ssp = export_ssp(scenario, spec, fmu_dir, work / "system.ssp")
        container = export_container(scenario, spec, fmu_dir, work / "Aero2Loop.fmu")
        runners: dict[str, tuple[str, Callable[[], Timing]]] = {
            "cosim master, native loop (python -m cosim)":
                ("Gauss-Seidel", lambda: time_master(scenario, fmu_dir, "native", "gauss-seidel")),
            "cosim master, native loop, --algorithm jacobi":
                ("Jacobi", lambda: time_master(scenario, fmu_dir, "native", "jacobi")),
            "cosim master, Python loop (--loop python)":
                ("Gauss-Seidel", lambda: time_master(scenario, fmu_dir, "python", "gauss-seidel")),
            "direct in-process (fmu_src)": ("Gauss-Seidel", lambda: time_direct(scenario)),
            "fmpy.ssp.simulate_ssp (.ssp)": ("Jacobi", lambda: time_fmpy_ssp(scenario, ssp)),
            "container FMU under FMPy (fmu-manipulation-toolbox)":
                ("Gauss-Seidel (sequential)", lambda: time_container(scenario, container, work)),
            "libcosim (libcosimpy, .ssp)": ("Jacobi", lambda: time_libcosim(scenario, ssp)),
        }
        timings = {label: (scheme, []) for label, (scheme, _) in runners.items()}
        for _ in range(args.repeat):
            for label, (_, run) in runners.items():
                timings[label][1].append(run())
    print(f"scenario {scenario.name}: {scenario.duration:g} s at h = {scenario.step * 1e3:g} ms "
          f"({scenario.steps} steps), median of {args.repeat}")
    print(table(scenario, timings))
    return 0


if __name__ == "__main__":
    status = main()
    # Skip the interpreter's teardown: with libcosim executions and pythonfmu instances kept
    # alive (above), tearing them down at exit aborted the process now and then ("corrupted
    # double-linked list", seen in CI after the table was printed). Nothing is left to write.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
