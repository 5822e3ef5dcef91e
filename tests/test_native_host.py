"""The FMUs in a host with no Python in it, as native FMI tools load them.

``tests/native_host.c`` is a small native FMI host of the project's own: compiled here with
the machine's compiler, it loads each FMU's ``binaries/linux64/<id>.so`` with
``dlopen(RTLD_LOCAL)`` and runs it with a Gauss-Seidel master like the project's. It runs in
a subprocess with an empty environment (no LD_PRELOAD, PYTHONHOME, PYTHONPATH, not even
PATH), so what it finds of Python is what the FMU's loader (``cosim/fmus/loader.c``) loads:
by default the CPython that built the FMUs (this test session's), else the libpython named
by ``AERO2_FMU_LIBPYTHON``. Every test waits for the host to exit.
"""
from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.fmus.build import FMUS
from cosim.fmus.compiler import compiler
from cosim.fmus.native import LIBPYTHON_VARIABLE, REQUIRED_PYTHON, TOOL, libpython
from cosim.master.runner import run_scenario
from cosim.master.system import DIRECT_SYSTEM, SIGNAL_SOURCE, load_system
from cosim.scenarios.scenario import load_scenario
from cosim.ssp.export import export_components, internal_reference_values

from fmu_helpers import BuiltFMU

HOST_SOURCE = Path(__file__).with_name("native_host.c")
ROOT = Path(__file__).resolve().parent.parent
NO_PYTHON = "python in the process before loading: no"
SIGINT_KEPT = "SIGINT: unchanged"
REQUIRED = f"{REQUIRED_PYTHON[0]}.{REQUIRED_PYTHON[1]}"
LOOP_OUTPUTS = {"Aero2Plant": ("theta", "psi", "theta_dot", "psi_dot"),
                "IPBSMC": ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi")}
"""The closed loop's outputs compared with the master's columns."""
MASTER_ROW_SHIFT = {"Aero2Plant": 1, "IPBSMC": 0}
"""The host's row k holds every output after step k; the master's row k holds what the
controller sampled at t_k (the plant's outputs before step k) and the controller's outputs
of step k: the host's plant row k is the master's row k + 1."""


def _compile(source: Path, target: Path, *flags: str) -> Path:
    done = subprocess.run([*compiler(), *flags, "-o", str(target), str(source), "-ldl"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return target


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    """The compiled host (no fused multiply-add: its t0 + k h rounds as the master's)."""
    return _compile(HOST_SOURCE, tmp_path_factory.mktemp("host") / "native_host", "-O2",
                    "-ffp-contract=off")


def _value_line(fmu: BuiltFMU, index: int, name: str, value) -> str:
    var = fmu.variables[name]
    text = {"Real": repr(float(value)), "Integer": str(int(value)),
            "Boolean": str(int(bool(value))), "String": str(value)}[var.type]
    return f"{var.type.lower()} {index} {var.valueReference} {text}"


def _plan(fmus: list[BuiltFMU], values: list[dict] = (), connections=(), outputs=(),
          run: tuple | None = None, leave: bool = False) -> str:
    """A plan for the host (see native_host.c): the FMUs in stepping order, their start
    values, ``connections`` ((i, output, j, input) by name), ``outputs`` ((i, name)) and the
    run (t0, h, steps, stop)."""
    lines = [f"fmu {f.unzip_dir} {f.model_description.coSimulation.modelIdentifier} "
             f"{f.model_description.guid}" for f in fmus]
    for i, fmu_values in enumerate(values):
        lines += [_value_line(fmus[i], i, name, value) for name, value in fmu_values.items()]
    lines += [f"connect {i} {fmus[i].vr(out)} {j} {fmus[j].vr(inp)}" for i, out, j, inp in connections]
    lines += [f"output {i} {fmus[i].vr(name)}" for i, name in outputs]
    if run is not None:
        lines.append("run {!r} {!r} {} {!r}".format(*run))
    if leave:
        lines.append("leave")
    return "\n".join(lines) + "\n"


def _run(host: Path, plan: str, tmp_path: Path,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The host on ``plan`` in a clean environment (``env`` only): waits for its exit."""
    plan_file = tmp_path / "plan.txt"
    plan_file.write_text(plan, encoding="utf-8")
    return subprocess.run([str(host), str(plan_file)], env=env or {}, capture_output=True,
                          text=True, timeout=600)


def _rows(proc: subprocess.CompletedProcess) -> np.ndarray:
    """The host's rows, after checking that it had no Python before loading the FMUs and
    that they left its SIGINT as it was."""
    lines = proc.stdout.splitlines()
    assert lines[0] == NO_PYTHON, proc.stdout[:200]
    assert lines[-1] == SIGINT_KEPT, lines[-1]
    return np.array([[float(v) for v in line.split()[1:]] for line in lines[1:-1]])


def _logged_errors(proc: subprocess.CompletedProcess) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith("log error")]


# --- every FMU, alone ----------------------------------------------------------------------

@pytest.mark.parametrize("name", [n for n in FMUS if n != "Aero2HIL"])
def test_each_fmu_steps_in_a_host_without_python(host, built_fmus, tmp_path, name):
    """Instantiated, initialised and stepped 50 times at 2 ms with its defaults; every
    Real output finite, nothing logged as an error, exit 0."""
    fmu = built_fmus[name]
    outputs = [(0, v.name) for v in fmu.model_description.modelVariables
               if v.causality == "output" and v.type == "Real"]
    proc = _run(host, _plan([fmu], outputs=outputs, run=(0.0, 0.002, 50, 0.1)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = _rows(proc)
    assert rows.shape == (50, len(outputs))
    assert np.isfinite(rows).all()
    assert not _logged_errors(proc), proc.stderr


def test_aero2hil_instantiates_in_a_host_without_python(host, built_fmus, tmp_path):
    """The device FMU needs a device to step: it is instantiated and freed."""
    proc = _run(host, _plan([built_fmus["Aero2HIL"]]), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [NO_PYTHON, SIGINT_KEPT]


@pytest.mark.parametrize("leave", [False, True], ids=["freed", "left-at-exit"])
def test_lqr_exits_cleanly(host, built_fmus, tmp_path, leave):
    """LQR imports numpy and scipy (from the build's venv) and aborted native hosts at exit
    (``free(): corrupted unsorted chunks``, 10 of 10 runs): now exit 0, whether the host
    frees its instance or exits with it alive, in each of 3 runs; and the host's SIGINT is
    its own (numpy's import of Python's signal module took it)."""
    fmu = built_fmus["LQR"]
    plan = _plan([fmu], outputs=[(0, "Vp"), (0, "K_Vp_e_theta")], run=(0.0, 0.002, 100, 0.2),
                 leave=leave)
    for _ in range(3):
        proc = _run(host, plan, tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert "corrupted" not in proc.stderr
        rows = _rows(proc)
        assert rows.shape == (100, 2) and rows[0, 1] != 0.0  # K from scipy's Riccati solver


# --- the closed loop against the master ------------------------------------------------------

def test_closed_loop_agrees_with_the_master(host, built_fmus, fmu_dir, tmp_path):
    """Aero2Plant and IPBSMC alone (the direct system), the controller tracking its internal
    reference (no signal source needed), verify_undisturbed's values, 30 s at 2 ms:
    Gauss-Seidel in the native host against :func:`run_scenario` with the same algorithm and
    the same first step, row by row, to 1e-12."""
    spec = load_system(DIRECT_SYSTEM)
    scenario = load_scenario("verify_undisturbed").with_changes(estimator_values={})
    scenario = scenario.with_changes(controller_values={**scenario.controller_values,
                                                        **internal_reference_values(scenario)})
    master = run_scenario(scenario, spec, fmu_dir=fmu_dir, progress=False)
    assert master.complete, master.error
    components = export_components(scenario, spec, fmu_dir)  # stepping order, values as set
    names = [c.name for c in components]
    fmus = [built_fmus[name] for name in names]
    connections = [(names.index(c.source), c.source_var, names.index(c.target), c.target_var)
                   for c in spec.connections if SIGNAL_SOURCE not in (c.source, c.target)]
    outputs = [(comp, out) for comp, outs in LOOP_OUTPUTS.items() for out in outs]
    plan = _plan(fmus, [c.values for c in components], connections,
                 [(names.index(comp), out) for comp, out in outputs],
                 run=(0.0, scenario.step, scenario.steps, scenario.duration))
    proc = _run(host, plan, tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = _rows(proc)
    steps = scenario.steps
    assert rows.shape == (steps, len(outputs))
    for column, (comp, name) in enumerate(outputs):
        shift = MASTER_ROW_SHIFT[comp]
        diff = np.abs(rows[:steps - shift, column] - master.columns[name][shift:]).max()
        assert diff <= 1e-12, (name, diff)
    assert np.abs(master.columns["psi"]).max() > 1.5  # the loop moved: psi_ref reaches 1.6 rad


# --- which CPython --------------------------------------------------------------------------

def test_a_missing_libpython_is_said_by_instantiate(host, built_fmus, tmp_path):
    """``AERO2_FMU_LIBPYTHON`` naming no file: fmi2Instantiate returns NULL after one line
    through the host's logger that says what was tried and what to do."""
    missing = tmp_path / "nowhere" / "libpython3.11.so"
    proc = _run(host, _plan([built_fmus["IPBSMC"]]), tmp_path, {LIBPYTHON_VARIABLE: str(missing)})
    assert proc.returncode == 3, proc.stderr
    (line,) = _logged_errors(proc)
    assert line.startswith(f"log error logStatusError: IPBSMC needs CPython >= {REQUIRED}: cannot "
                           f"load {missing} (from {LIBPYTHON_VARIABLE}): "), line
    assert line.endswith(f"set {LIBPYTHON_VARIABLE} to the path of the libpython3.X.so of a "
                         f"CPython >= {REQUIRED}"), line


def test_a_libpython_too_old_is_said_by_instantiate(host, built_fmus, tmp_path):
    """A libpython that says it is 3.10 (a stand-in compiled here): refused by name and
    version, NULL from fmi2Instantiate."""
    fake_source = tmp_path / "fake_python.c"
    fake_source.write_text('const char *Py_GetVersion(void) { return "3.10.0 (stand-in)"; }\n')
    fake = _compile(fake_source, tmp_path / "libpython3.10.so", "-shared", "-fPIC")
    proc = _run(host, _plan([built_fmus["IPBSMC"]]), tmp_path, {LIBPYTHON_VARIABLE: str(fake)})
    assert proc.returncode == 3, proc.stderr
    assert _logged_errors(proc) == [
        f"log error logStatusError: IPBSMC needs CPython >= {REQUIRED}; {fake} (from "
        f"{LIBPYTHON_VARIABLE}) is 3.10.0: set {LIBPYTHON_VARIABLE} to the path of the "
        f"libpython3.X.so of a CPython >= {REQUIRED}"]


def test_a_preloaded_libpython_is_the_one_initialised(host, built_fmus, tmp_path):
    """A host process that has a libpython nobody initialised (LD_PRELOAD, the old
    workaround): the loader initialises that one and loads no other."""
    proc = _run(host, _plan([built_fmus["IPBSMC"]], outputs=[(0, "Vp")], run=(0.0, 0.002, 5, 0.1)),
                tmp_path, {"LD_PRELOAD": libpython()})
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "python in the process before loading: yes"
    assert len(lines) == 7 and lines[-1] == SIGINT_KEPT


def test_a_python_host_gets_no_second_interpreter(controller_fmu, tmp_path):
    """In a Python process (FMPy) the FMU's loader loads no libpython at all: with
    ``AERO2_FMU_LIBPYTHON`` naming nothing, the FMU still instantiates and steps, and the
    process maps one libpython, its own."""
    code = ("import sys\n"
            f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "from pathlib import Path\n"
            "from fmu_helpers import BuiltFMU, FMUInstance\n"
            f"fmu = BuiltFMU.load({str(controller_fmu.path)!r}, {str(tmp_path / 'x')!r})\n"
            "instance = FMUInstance(fmu, 'one_interpreter')\n"
            "instance.initialize()\n"
            "instance.do_step(0.0, 0.002)\n"
            "print(len({line.split()[-1] for line in Path('/proc/self/maps').read_text()"
            ".splitlines() if 'libpython' in line}))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=ROOT,
                          env={LIBPYTHON_VARIABLE: str(tmp_path / "nowhere.so"), "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) <= 1, proc.stdout  # none for a CPython linked statically


# --- what the FMUs declare ------------------------------------------------------------------

@pytest.mark.parametrize("name", list(FMUS))
def test_model_description_declares_what_the_target_needs(built_fmus, name):
    """Every FMU: CPython >= 3.11 and the override variable in its description and in a
    vendor annotation; numpy and scipy for LQR only."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(built_fmus[name].path) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
        names = archive.namelist()
    packages = " and ".join(FMUS[name].packages)
    assert packages == ("numpy and scipy" if name == "LQR" else "")
    description = root.get("description")
    assert f"Needs CPython >= {REQUIRED}{f' with {packages}' if packages else ''} on the target" \
        in description
    assert LIBPYTHON_VARIABLE in description
    (needs,) = root.find(f"VendorAnnotations/Tool[@name='{TOOL}']")
    assert needs.get("python") == f">={REQUIRED}"
    assert needs.get("packages", "") == " ".join(FMUS[name].packages)
    assert needs.get("libpythonVariable") == LIBPYTHON_VARIABLE
    assert {f"binaries/linux64/{name}.so", f"binaries/linux64/{name}_pythonfmu.so",
            "resources/python_runtime.txt"} <= set(names)


def test_without_a_compiler_the_fmu_is_pythonfmus_own(host, tmp_path):
    """No compiler at build time: one warning line; the FMU keeps pythonfmu's library as
    its linux64 binary (no loader, no record), says so in its description, loads in FMPy
    and not in a host without Python."""
    out = tmp_path / "fmus"
    env = {"CC": "no-such-compiler-here", "COSIM_CACHE_DIR": str(tmp_path / "empty_cache")}
    code = (f"from cosim.fmus.build import build_fmu\nbuild_fmu('IPBSMC', {str(out)!r})\n"
            "from fmpy import simulate_fmu\n"
            f"print(simulate_fmu({str(out / 'IPBSMC.fmu')!r}, stop_time=0.01, step_size=0.002)"
            "['time'][-1])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env={**env, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert math.isclose(float(proc.stdout.split()[-1]), 0.01)
    (warning,) = proc.stderr.strip().splitlines()
    assert warning == ("WARNING: the FMUs are built without their native loader ($CC names "
                       "'no-such-compiler-here', which is not on the PATH): they load in Python "
                       "hosts (FMPy, libcosimpy) but not in native FMI tools")
    with zipfile.ZipFile(out / "IPBSMC.fmu") as archive:
        names = archive.namelist()
    assert [n for n in names if n.startswith("binaries/linux64/")] == ["binaries/linux64/IPBSMC.so"]
    assert "resources/python_runtime.txt" not in names
    fmu = BuiltFMU.load(out / "IPBSMC.fmu", tmp_path / "extracted")
    assert "built without its native loader" in fmu.model_description.description
    proc = _run(host, _plan([fmu]), tmp_path)
    assert proc.returncode == 5 and "undefined symbol" in proc.stderr, proc.stderr
