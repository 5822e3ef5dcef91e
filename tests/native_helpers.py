"""The tests' native FMI host (``tests/native_host.c``): compiling it, writing its plans,
running it in a clean environment and reading what it printed (tests/test_native_host.py,
tests/test_native_loader.py; the compiled host is the ``host`` fixture of conftest.py)."""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

from cosim.fmus.compiler import compiler
from cosim.fmus.native import REQUIRED_PYTHON

from fmu_helpers import BuiltFMU

HOST_SOURCE = Path(__file__).with_name("native_host.c")
NO_PYTHON = "python in the process before loading: no"
SIGINT_KEPT = "SIGINT: unchanged"
REQUIRED = f"{REQUIRED_PYTHON[0]}.{REQUIRED_PYTHON[1]}"
def compile_c(source: Path, target: Path, *flags: str) -> Path:
    done = subprocess.run([*compiler(), *flags, "-o", str(target), str(source), "-ldl"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return target


def value_line(fmu: BuiltFMU, index: int, name: str, value) -> str:
    var = fmu.variables[name]
    text = {"Real": repr(float(value)), "Integer": str(int(value)),
            "Boolean": str(int(bool(value))), "String": str(value)}[var.type]
    return f"{var.type.lower()} {index} {var.valueReference} {text}"


def host_plan(fmus: list[BuiltFMU], values: list[dict] = (), connections=(), outputs=(),
          run: tuple | None = None, leave: bool = False, threads: bool = False,
          then: tuple[str, ...] = ()) -> str:
    """A plan for the host (see native_host.c): the FMUs in stepping order (instantiated at
    once from one thread each if ``threads``), their start values, ``connections`` ((i,
    output, j, input) by name), ``outputs`` ((i, name)), the run (t0, h, steps, stop) and
    the directives ``then``."""
    lines = ["threads"] if threads else []
    lines += [f"fmu {f.unzip_dir} {f.model_description.coSimulation.modelIdentifier} "
             f"{f.model_description.guid}" for f in fmus]
    for i, fmu_values in enumerate(values):
        lines += [value_line(fmus[i], i, name, value) for name, value in fmu_values.items()]
    lines += [f"connect {i} {fmus[i].vr(out)} {j} {fmus[j].vr(inp)}" for i, out, j, inp in connections]
    lines += [f"output {i} {fmus[i].vr(name)}" for i, name in outputs]
    if run is not None:
        lines.append("run {!r} {!r} {} {!r}".format(*run))
    lines += then
    if leave:
        lines.append("leave")
    return "\n".join(lines) + "\n"


def run_host(host: Path, plan: str, tmp_path: Path,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The host on ``plan`` in a clean environment (``env`` only): waits for its exit."""
    plan_file = tmp_path / "plan.txt"
    plan_file.write_text(plan, encoding="utf-8")
    return subprocess.run([str(host), str(plan_file)], env=env or {}, capture_output=True,
                          text=True, timeout=600)


def host_rows(proc: subprocess.CompletedProcess) -> np.ndarray:
    """The host's rows, after checking that it had no Python before loading the FMUs and
    that they left its SIGINT as it was."""
    lines = proc.stdout.splitlines()
    assert lines[0] == NO_PYTHON, proc.stdout[:200]
    assert lines[-1] == SIGINT_KEPT, lines[-1]
    return np.array([[float(v) for v in line.split()[1:]] for line in lines[1:-1]])


def logged_errors(proc: subprocess.CompletedProcess) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith("log error")]
