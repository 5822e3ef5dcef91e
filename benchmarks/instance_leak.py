"""Memory kept by each instantiate/free cycle of a project FMU, and what is kept.

    python benchmarks/instance_leak.py [--fmu Aero2Plant] [--cycles 200]

Each cycle instantiates the FMU through FMPy and frees it; the script prints the resident
memory gained per cycle, the slave classes alive afterwards, and the growth of ``sys.path``.
Prints figures; asserts nothing.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.fmus.build import FMUS, build_fmu


def resident_mb() -> float:
    """Resident set size of this process, MB (Linux)."""
    with open("/proc/self/statm", encoding="ascii") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def classes_named(name: str) -> int:
    gc.collect()
    return sum(1 for obj in gc.get_objects() if isinstance(obj, type) and obj.__name__ == name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", default="Aero2Plant", choices=sorted(FMUS))
    parser.add_argument("--cycles", type=int, default=200)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu(args.fmu, Path(tmp))
        md = read_model_description(str(path))
        unzip = extract(str(path))

        def cycle(count: int) -> None:
            for i in range(count):
                slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName=f"i{i}",
                                  modelIdentifier=md.coSimulation.modelIdentifier)
                slave.instantiate()
                slave.freeInstance()
                slave.freeLibrary()

        cycle(5)  # imports and first-use allocations out of the way
        before = resident_mb(), classes_named(args.fmu), len(sys.path)
        cycle(args.cycles)
        after = resident_mb(), classes_named(args.fmu), len(sys.path)
    print(f"{args.fmu}: {args.cycles} instantiate/free cycles through FMPy")
    print(f"  resident memory  +{(after[0] - before[0]) * 1e3 / args.cycles:.1f} KB per cycle")
    print(f"  {args.fmu} classes alive: {before[1]} -> {after[1]} "
          f"(pythonfmu's instantiation reloads the slave module: a new class each time, "
          f"the old ones kept)")
    print(f"  sys.path entries: {before[2]} -> {after[2]} "
          f"(pythonfmu inserts the resources folder at each instantiation)")


if __name__ == "__main__":
    main()
