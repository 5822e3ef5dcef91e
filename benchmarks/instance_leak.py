"""Memory kept by each instantiate/free cycle of a project FMU, and what is kept.

    python benchmarks/instance_leak.py [--fmu Aero2Plant] [--cycles 200]

Each cycle instantiates the FMU through FMPy and frees it (``--keep-library``: the library
stays loaded, as in a host that reuses it); the script prints the resident memory gained per
cycle, the traced Python memory (tracemalloc) gained per cycle, the slave classes alive
afterwards, and the growth of ``sys.path`` and ``sys.modules``. Prints figures; asserts
nothing.

What a cycle kept, and what keeps it now: pythonfmu 0.7 runs the slave module's source again
at each instantiation and keeps every class that run defines (about 25 KB each, with its
variable table); the FMUs' slave module is a stand-in that defines none
(cosim/fmus/build.py, ``SLAVE_MODULE``), which also keeps one entry of the resources folder
on ``sys.path``. What is left (about 1.4 KB traced per cycle) is pythonfmu's own: the
``__mro__`` list and the class names it builds in that run and never releases, and the
path string it inserts.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import tracemalloc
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
    parser.add_argument("--keep-library", action="store_true",
                        help="do not unload the FMU's library after each cycle")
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
                if not args.keep_library:
                    slave.freeLibrary()

        cycle(5)  # imports and first-use allocations out of the way
        before = resident_mb(), classes_named(args.fmu), len(sys.path), len(sys.modules)
        cycle(args.cycles)
        after = resident_mb(), classes_named(args.fmu), len(sys.path), len(sys.modules)
        # Traced apart: tracemalloc's own record of every block kept would count in the RSS.
        traced = min(args.cycles, 200)
        tracemalloc.start()
        start = tracemalloc.get_traced_memory()[0]
        cycle(traced)
        gc.collect()
        kept = tracemalloc.get_traced_memory()[0] - start
        tracemalloc.stop()
    print(f"{args.fmu}: {args.cycles} instantiate/free cycles through FMPy")
    print(f"  resident memory  +{(after[0] - before[0]) * 1e3 / args.cycles:.1f} KB per cycle")
    print(f"  traced (Python)  +{kept / traced:.0f} B per cycle (over {traced} more cycles)")
    print(f"  {args.fmu} classes alive: {before[1]} -> {after[1]}")
    print(f"  sys.path entries: {before[2]} -> {after[2]}")
    print(f"  sys.modules entries: {before[3]} -> {after[3]}")


if __name__ == "__main__":
    main()
