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

from cosim.fmus.build import FMUS, is_current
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
                    "-ffp-contract=off", "-pthread")


def _value_line(fmu: BuiltFMU, index: int, name: str, value) -> str:
    var = fmu.variables[name]
    text = {"Real": repr(float(value)), "Integer": str(int(value)),
            "Boolean": str(int(bool(value))), "String": str(value)}[var.type]
    return f"{var.type.lower()} {index} {var.valueReference} {text}"


def _plan(fmus: list[BuiltFMU], values: list[dict] = (), connections=(), outputs=(),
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
        lines += [_value_line(fmus[i], i, name, value) for name, value in fmu_values.items()]
    lines += [f"connect {i} {fmus[i].vr(out)} {j} {fmus[j].vr(inp)}" for i, out, j, inp in connections]
    lines += [f"output {i} {fmus[i].vr(name)}" for i, name in outputs]
    if run is not None:
        lines.append("run {!r} {!r} {} {!r}".format(*run))
    lines += then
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


def test_a_rejected_value_is_an_error_of_its_call_in_a_native_host(host, built_fmus, tmp_path):
    """The status of the call that rejects a value (issue 15 item 2) in a host with no Python:
    the start value lambda_theta = -3 makes fmi2SetReal itself return fmi2Error (the host
    exits 4 at that call), with the slave's message, logged text as text."""
    proc = _run(host, _plan([built_fmus["IPBSMC"]], values=[{"lambda_theta": -3.0}],
                            run=(0.0, 0.002, 5, 0.01)), tmp_path)
    assert proc.returncode == 4, proc.stderr
    assert any("lambda_theta = -3.0 rejected" in line for line in _logged_errors(proc)), proc.stderr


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


def test_two_fmus_instantiated_at_once_from_two_threads(host, built_fmus, tmp_path):
    """Aero2Plant and IPBSMC, each with its own copy of the loader, instantiated at the same
    moment from two threads (both copies found no CPython and initialised one: the host
    crashed): in each of 5 runs exit 0 and both step."""
    fmus = [built_fmus["Aero2Plant"], built_fmus["IPBSMC"]]
    plan = _plan(fmus, outputs=[(0, "theta"), (1, "Vp")], run=(0.0, 0.002, 5, 0.1), threads=True)
    for _ in range(5):
        proc = _run(host, plan, tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert _rows(proc).shape == (5, 2)
        assert not _logged_errors(proc), proc.stderr


def test_calls_without_an_instance_say_error(host, built_fmus, tmp_path):
    """Once pythonfmu's library is loaded, every call with a NULL instance returns fmi2Error
    (pythonfmu's own dereferenced it) and fmi2FreeInstance(NULL) does nothing."""
    proc = _run(host, _plan([built_fmus["IPBSMC"]], then=("null-calls 0",)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[1] == "null calls: 0 not fmi2Error"


def test_instantiate_refuses_what_pythonfmu_crashes_on(host, built_fmus, tmp_path):
    """A second fmi2Instantiate with no resource location, with a resources folder that is
    not there, or with no instance name: NULL after one logged line each; the FMU still
    instantiates after them."""
    fmu = built_fmus["IPBSMC"]
    hows = ("null-resources", "no-resources", "null-name", "ok")
    proc = _run(host, _plan([fmu], then=tuple(f"instantiate 0 {how}" for how in hows)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[1:-1] == [f"instantiate {how}: NULL" for how in hows[:3]] + [
        "instantiate ok: instance"]
    resources = f"file://{fmu.unzip_dir}/resources-not-there"
    assert _logged_errors(proc) == [
        "log error logStatusError: fmi2Instantiate: fmuResourceLocation is NULL",
        f"log error logStatusError: fmuResourceLocation {resources} is not the FMU's resources "
        "folder: its slavemodule.txt cannot be read (No such file or directory)",
        "log error logStatusError: fmi2Instantiate: instanceName is NULL"]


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


LIBPYTHON_313 = Path("/root/.pyenv/versions/3.13.0/lib/libpython3.13.so.1.0")


def _has_numpy(libpython: Path) -> bool:
    python = libpython.parents[1] / "bin" / "python3"
    return subprocess.run([str(python), "-c", "import numpy"], capture_output=True,
                          env={}).returncode == 0


@pytest.mark.skipif(not LIBPYTHON_313.is_file() or _has_numpy(LIBPYTHON_313),
                    reason=f"needs a CPython >= 3.11 without numpy at {LIBPYTHON_313}")
def test_lqr_without_numpy_fails_at_exit_initialization(host, built_fmus, tmp_path):
    """A failed initialisation is an error of the call that failed: LQR on a CPython with no
    numpy returns fmi2Error from fmi2ExitInitializationMode (the host exits 4), saying why."""
    proc = _run(host, _plan([built_fmus["LQR"]], run=(0.0, 0.002, 5, 0.01)), tmp_path,
                {LIBPYTHON_VARIABLE: str(LIBPYTHON_313)})
    assert proc.returncode == 4, proc.stderr
    assert any("numpy" in line for line in _logged_errors(proc)), proc.stderr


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


PYTHON_310 = Path("/root/.pyenv/versions/3.10.13/bin/python")
CTYPES_HOST = """
import ctypes, sys
folder, ident, guid = sys.argv[1:4]
lib = ctypes.CDLL(f"{folder}/binaries/linux64/{ident}.so", mode=ctypes.RTLD_LOCAL)
# The loader passes a message as the format with no arguments (each '%' doubled), as
# pythonfmu passes a slave's: a Python host, which formats nothing, reads it as it is.
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p)
logger = LOGGER(lambda env, name, status, category, message: print(message.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step_finished", ctypes.c_void_p), ("environment", ctypes.c_void_p)]
callbacks = Callbacks(logger, None, None, None, None)
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                ctypes.c_char_p, ctypes.POINTER(Callbacks), ctypes.c_int,
                                ctypes.c_int]
c = lib.fmi2Instantiate(ident.encode(), 1, guid.encode(),
                        f"file://{folder}/resources".encode(), ctypes.byref(callbacks), 0, 0)
print("instance" if c else "NULL")
"""


@pytest.mark.skipif(not PYTHON_310.is_file(), reason=f"no CPython 3.10 at {PYTHON_310}")
def test_a_python_host_too_old_is_refused(controller_fmu, tmp_path):
    """A Python host's own CPython is checked too: a ctypes host run by CPython 3.10 gets
    NULL after one line saying so (pythonfmu's library would run the 3.11 code in it)."""
    (tmp_path / "host.py").write_text(CTYPES_HOST)
    md = controller_fmu.model_description
    proc = subprocess.run([str(PYTHON_310), str(tmp_path / "host.py"),
                           str(controller_fmu.unzip_dir), md.coSimulation.modelIdentifier, md.guid],
                          capture_output=True, text=True, timeout=600, env={})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        f"IPBSMC needs CPython >= {REQUIRED}; the host process's CPython is 3.10.13: run the FMU "
        f"in a CPython >= {REQUIRED}", "NULL"]


EMBEDDER = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef void *(*instantiate_fn)(const char *, int, const char *, const char *, const void *,
                                int, int);
int main(int argc, char **argv)  /* embedder LIBPYTHON DIR ID GUID */
{
    (void)argc;
    void *py = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    ((void (*)(void))dlsym(py, "Py_Initialize"))();
    ((void *(*)(void))dlsym(py, "PyEval_SaveThread"))();
    char path[4096], resources[4200], line[4096], last[4096] = "";
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[2], argv[3]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[2]);
    instantiate_fn instantiate = (instantiate_fn)dlsym(dlopen(path, RTLD_NOW | RTLD_LOCAL),
                                                       "fmi2Instantiate");
    void *callbacks[5] = {(void *)printf, (void *)calloc, (void *)free, NULL, NULL};
    void *c = instantiate(argv[3], 1, argv[4], resources, callbacks, 0, 0);
    printf("%s\n", c ? "instance" : "NULL");
    FILE *maps = fopen("/proc/self/maps", "r");
    int n = 0;
    while (fgets(line, sizeof line, maps))
        if (strstr(line, "/libpython3") && strcmp(strrchr(line, ' '), last) != 0)
            n++, snprintf(last, sizeof last, "%s", strrchr(line, ' '));
    printf("libpython files mapped: %d\n", n);
    return 0;
}
"""


def test_a_host_private_libpython_is_the_one_used(built_fmus, tmp_path):
    """A native host that embeds CPython with dlopen(RTLD_LOCAL), out of the global scope:
    the loader uses that interpreter, and the process maps no second libpython."""
    (tmp_path / "embedder.c").write_text(EMBEDDER)
    embedder = _compile(tmp_path / "embedder.c", tmp_path / "embedder")
    fmu = built_fmus["IPBSMC"]
    proc = subprocess.run([str(embedder), libpython(), str(fmu.unzip_dir), "IPBSMC",
                           fmu.model_description.guid], capture_output=True, text=True,
                          timeout=600, env={})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["instance", "libpython files mapped: 1"], proc.stdout


def test_a_python_host_unloads_what_it_frees(controller_fmu, tmp_path):
    """FMPy extracts a fresh copy of the FMU for every simulation and unloads it after: the
    loader lets pythonfmu's library go with it (it pinned both to the end of the process:
    every copy ever extracted stayed mapped, 2 files a run); at most the first copy of
    pythonfmu's library stays (its STB_GNU_UNIQUE symbols pin it), as without the loader."""
    code = ("from pathlib import Path\n"
            "from fmpy import simulate_fmu\n"
            "for _ in range(5):\n"
            f"    simulate_fmu({str(controller_fmu.path)!r}, stop_time=0.004, step_size=0.002)\n"
            "print(len({line.split(None, 5)[-1] for line in Path('/proc/self/maps').read_text()"
            ".splitlines() if 'binaries/linux64' in line}))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env={"PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) <= 1, proc.stdout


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


def test_an_fmu_built_without_the_loader_is_stale_once_there_is_a_compiler(tmp_path):
    """Built with a compiler that fails (``CC=/bin/false``): one warning line, and the FMU
    runs in FMPy and is current there; in this process, which has a compiler, it is not
    (it would be built again, with the loader)."""
    out = tmp_path / "fmus"
    code = (f"from cosim.fmus.build import build_fmu, is_current\n"
            f"fmu = build_fmu('IPBSMC', {str(out)!r})\n"
            "from fmpy import simulate_fmu\n"
            "print(simulate_fmu(fmu, stop_time=0.01, step_size=0.002)['time'][-1])\n"
            "print(is_current(fmu, 'IPBSMC'))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=ROOT,
                          env={"CC": "/bin/false", "COSIM_CACHE_DIR": str(tmp_path / "cache"),
                               "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    (warning,) = proc.stderr.strip().splitlines()
    assert warning.startswith("WARNING: the FMUs are built without their native loader "
                              "(/bin/false failed (exit 1))"), warning
    time, current = proc.stdout.split()
    assert math.isclose(float(time), 0.01) and current == "True"
    assert not is_current(out / "IPBSMC.fmu", "IPBSMC")


def test_a_build_in_a_fresh_interpreter_passes_its_warning_on(tmp_path, monkeypatch, capsys):
    """A process whose pythonfmu is an FMU's bundled copy builds in a child interpreter: the
    child's warning that the loader could not be compiled reaches this process's stderr."""
    from cosim.fmus import build

    monkeypatch.setattr(build, "_pythonfmu_is_installed_copy", lambda: False)
    monkeypatch.setenv("CC", "/bin/false")
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    target = build.build_fmu("IPBSMC", tmp_path / "fmus")
    assert target.is_file()
    (warning,) = capsys.readouterr().err.strip().splitlines()
    assert warning.startswith("WARNING: the FMUs are built without their native loader"), warning


def test_the_loader_is_compiled_for_x86_64_only(monkeypatch, capsys):
    """binaries/linux64 is x86-64: on another machine the loader is not compiled into it
    (one warning line), as without a compiler."""
    from cosim.fmus import native

    monkeypatch.setattr(native, "_loader", None)
    monkeypatch.setattr(native, "_unavailable", None)
    monkeypatch.setattr(native.platform, "machine", lambda: "aarch64")
    assert native.loader_library() is None
    (warning,) = capsys.readouterr().err.strip().splitlines()
    assert "(binaries/linux64 is x86-64 and this machine is aarch64)" in warning, warning
