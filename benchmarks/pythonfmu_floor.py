"""What a pythonfmu FMU costs before it computes anything: two FMUs with the project's
interfaces (4 inputs/4 outputs like Aero2Plant, 10 inputs/6 outputs like IPBSMC) whose
doStep, set_real and get_real do nothing, closed in a loop by the cosim master exactly as
the real ones are, through its native and its Python step loop.

    python benchmarks/pythonfmu_floor.py [--steps 15000] [--repeat 5]

The difference between this floor and the real co-simulation is what the FMUs' own work and
the project's checks cost; the floor itself (the C++ wrapper, the Python calls, the value
conversions of pythonfmu) is what no master and no slave code can remove. Prints figures;
asserts nothing.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

EMPTY = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {name}(Fmi2Slave):
    """{inputs} inputs, {outputs} outputs, nothing computed."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range({inputs}):
            setattr(self, f"u{{i}}", 0.0)
            self.register_variable(Real(f"u{{i}}", causality=Fmi2Causality.input))
        for i in range({outputs}):
            setattr(self, f"y{{i}}", 0.0)
            self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output))

    # No per-value Python work either (pythonfmu's own set_real/get_real loop over the
    # variables with isinstance checks): what is left is the wrapper and the call itself.
    def set_real(self, vrs, values):
        pass

    def get_real(self, vrs):
        return [0.0] * len(vrs)

    def do_step(self, current_time, step_size):
        return True
'''


def build(folder: Path, name: str, inputs: int, outputs: int) -> Path:
    from pythonfmu.builder import FmuBuilder

    script = folder / f"{name.lower()}_floor.py"
    script.write_text(EMPTY.format(name=name, inputs=inputs, outputs=outputs))
    path = FmuBuilder.build_FMU(script, dest=folder, needsExecutionTool=False)
    sys.modules.pop(script.stem, None)
    return Path(path)


def loop_time(plant: Path, controller: Path, steps: int, loop: str) -> float:
    """Wall time of ``steps`` Gauss-Seidel steps of the two empty FMUs through the master's
    ``loop`` (native or python)."""
    from cosim.master.algorithms import GaussSeidel
    from cosim.master.slave import FMUSlave
    from cosim.master.system import Connection, System, SystemSpec

    connections = [Connection("P", f"y{i}", "C", f"u{i}") for i in range(4)]
    connections += [Connection("C", f"y{i}", "P", f"u{i}") for i in range(2)]
    connections += [Connection("scenario", "s", "C", f"u{i}") for i in range(4, 10)]
    connections += [Connection("scenario", "s", "P", f"u{i}") for i in range(2, 4)]
    spec = SystemSpec({"C": str(controller), "P": str(plant)}, connections, ["C", "P"], "P", "C",
                      Path("floor"))
    slaves = {"C": FMUSlave(controller, "C"), "P": FMUSlave(plant, "P")}
    try:
        system = System(spec, slaves, ["s"])
        for slave in slaves.values():
            slave.initialize(0.0, None)
        start = time.perf_counter()
        GaussSeidel(loop).run(system, 0.0, 0.002, steps, lambda begin, end: np.zeros((end - begin, 1)),
                              lambda k, t: None)
        return time.perf_counter() - start
    finally:
        for slave in slaves.values():
            slave.terminate()
        for slave in slaves.values():
            slave.free()


def direct_time(steps: int) -> float:
    """Wall time of the direct simulation of ``steps`` steps of the undisturbed scenario."""
    from cosim.scenarios.scenario import load_scenario
    from fmu_src.simulation import simulate_closed_loop

    scenario = load_scenario("undisturbed")
    case = scenario.with_changes(duration=steps * scenario.step).closed_loop_case()
    start = time.perf_counter()
    simulate_closed_loop(case)
    return time.perf_counter() - start


def in_process(steps: int) -> dict[str, float]:
    """µs per call of the real slaves' set/doStep/get, called as Python (no FMI)."""
    from controller_fmu.ipbsmc_slave import IPBSMC
    from plant_fmu.aero2plant_slave import Aero2Plant

    costs = {}
    for name, cls, inputs, outputs in (
            ("Aero2Plant", Aero2Plant, ("Vp", "Vy", "dVp", "dVy"), ("theta", "psi", "theta_dot", "psi_dot")),
            ("IPBSMC", IPBSMC, ("theta", "psi", "theta_dot", "psi_dot", "theta_ref", "psi_ref",
                                "theta_ref_dot", "psi_ref_dot", "theta_ref_ddot", "psi_ref_ddot"),
             ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi"))):
        slave = cls(instance_name=name)
        vr = {v.name: ref for ref, v in slave.vars.items()}
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        ins, outs = [vr[n] for n in inputs], [vr[n] for n in outputs]
        values = [0.5] * len(ins)
        for call, run in (("set", lambda k: slave.set_real(ins, values)),
                          ("doStep", lambda k: slave.do_step(k * 0.002, 0.002)),
                          ("get", lambda k: slave.get_real(outs))):
            start = time.perf_counter()
            for k in range(steps):
                run(k)
            costs[f"{name} {call}"] = (time.perf_counter() - start) / steps * 1e6
            if call == "doStep":
                slave.terminate()
    return costs


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=15000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        plant = build(Path(tmp), "FloorPlant", 4, 4)
        controller = build(Path(tmp), "FloorController", 10, 6)
        times = {"native": [], "python": [], "direct": []}
        for _ in range(args.repeat):  # interleaved: every variant sees the same machine
            for loop in ("native", "python"):
                times[loop].append(loop_time(plant, controller, args.steps, loop))
            times["direct"].append(direct_time(args.steps))
    per_step = {name: statistics.median(runs) / args.steps * 1e6 for name, runs in times.items()}
    direct = per_step.pop("direct")
    print(f"two empty pythonfmu FMUs, {args.steps} steps, median of {args.repeat}:")
    for loop, cost in per_step.items():
        print(f"  {loop:6s} loop: {cost:.1f} us/step, real-time factor at 2 ms: "
              f"{0.002e6 / cost:.0f}x")
    print(f"direct in-process simulation (fmu_src, no FMI): {direct:.1f} us/step")
    print(f"so no co-simulation of these FMUs can take less than (floor + direct) / direct = "
          f"{(per_step['native'] + direct) / direct:.2f} times the direct simulation "
          f"(native loop)")
    print("the project's slaves called in-process (no FMI), us per call:")
    for label, cost in in_process(args.steps).items():
        print(f"  {label:18s} {cost:.2f}")


if __name__ == "__main__":
    main()
