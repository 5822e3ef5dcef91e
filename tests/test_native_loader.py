"""Which CPython the FMUs' native loader (``cosim/fmus/loader.c``) takes, in native hosts and
in Python ones, and the loader's build: the override variable, an interpreter missing or too
old, a preloaded or host-private libpython, a Python host's own interpreter (never a second
one), unloading in Python hosts, an FMU built without a compiler. Native runs use the tests'
host (tests/native_host.c) in an empty environment and wait for its exit.
"""
from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.fmus.build import is_current
from cosim.fmus.native import LIBPYTHON_VARIABLE, libpython

from fmu_helpers import BuiltFMU
from native_helpers import REQUIRED, SIGINT_KEPT, compile_c, host_plan, logged_errors, run_host

ROOT = Path(__file__).resolve().parent.parent


def test_a_missing_libpython_is_said_by_instantiate(host, built_fmus, tmp_path):
    """``AERO2_FMU_LIBPYTHON`` naming no file: fmi2Instantiate returns NULL after one line
    through the host's logger that says what was tried and what to do."""
    missing = tmp_path / "nowhere" / "libpython3.11.so"
    proc = run_host(host, host_plan([built_fmus["IPBSMC"]]), tmp_path, {LIBPYTHON_VARIABLE: str(missing)})
    assert proc.returncode == 3, proc.stderr
    (line,) = logged_errors(proc)
    assert line.startswith(f"log error logStatusError: IPBSMC needs CPython >= {REQUIRED}: cannot "
                           f"load {missing} (from {LIBPYTHON_VARIABLE}): "), line
    assert line.endswith(f"set {LIBPYTHON_VARIABLE} to the path of the libpython3.X.so of a "
                         f"CPython >= {REQUIRED}"), line


def test_a_libpython_too_old_is_said_by_instantiate(host, built_fmus, tmp_path):
    """A libpython that says it is 3.10 (a stand-in compiled here): refused by name and
    version, NULL from fmi2Instantiate."""
    fake_source = tmp_path / "fake_python.c"
    fake_source.write_text('const char *Py_GetVersion(void) { return "3.10.0 (stand-in)"; }\n')
    fake = compile_c(fake_source, tmp_path / "libpython3.10.so", "-shared", "-fPIC")
    proc = run_host(host, host_plan([built_fmus["IPBSMC"]]), tmp_path, {LIBPYTHON_VARIABLE: str(fake)})
    assert proc.returncode == 3, proc.stderr
    assert logged_errors(proc) == [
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
    proc = run_host(host, host_plan([built_fmus["LQR"]], run=(0.0, 0.002, 5, 0.01)), tmp_path,
                {LIBPYTHON_VARIABLE: str(LIBPYTHON_313)})
    assert proc.returncode == 4, proc.stderr
    assert any("numpy" in line for line in logged_errors(proc)), proc.stderr


def test_a_preloaded_libpython_is_the_one_initialised(host, built_fmus, tmp_path):
    """A host process that has a libpython nobody initialised (LD_PRELOAD, the old
    workaround): the loader initialises that one and loads no other."""
    proc = run_host(host, host_plan([built_fmus["IPBSMC"]], outputs=[(0, "Vp")], run=(0.0, 0.002, 5, 0.1)),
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
    embedder = compile_c(tmp_path / "embedder.c", tmp_path / "embedder")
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
    proc = run_host(host, host_plan([fmu]), tmp_path)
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
            "print(is_current(fmu, 'IPBSMC'), flush=True)\n"
            # Out without the interpreter's teardown, as python -m cosim leaves: pythonfmu's
            # own library (this FMU has no loader to finish it first) races CPython's
            # finalisation at exit: "corrupted double-linked list" (SIGABRT) in one CI run,
            # after everything was printed.
            "import os; os._exit(0)\n")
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
