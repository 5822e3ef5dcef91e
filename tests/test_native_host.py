"""The FMUs in a host with no Python in it, as native FMI tools load them.

``tests/native_host.c`` is a small native FMI host of the project's own: compiled here with
the machine's compiler, it loads each FMU's ``binaries/linux64/<id>.so`` with
``dlopen(RTLD_LOCAL)`` and runs it with a Gauss-Seidel master like the project's. It runs in
a subprocess with an empty environment (no LD_PRELOAD, PYTHONHOME, PYTHONPATH, not even
PATH), so what it finds of Python is what the FMU's loader (``cosim/fmus/loader.c``) loads:
by default the CPython that built the FMUs (this test session's). Every test waits for the
host to exit. Which interpreter the loader takes, and the build of the loader itself, are in
tests/test_native_loader.py.
"""
from __future__ import annotations

import zipfile

import numpy as np
import pytest

from cosim.fmus.build import FMUS
from cosim.fmus.native import LIBPYTHON_VARIABLE, TOOL
from cosim.master.runner import run_scenario
from cosim.master.system import DIRECT_SYSTEM, SIGNAL_SOURCE, load_system
from cosim.scenarios.scenario import load_scenario
from cosim.ssp.export import export_components, internal_reference_values

from native_helpers import (NO_PYTHON, REQUIRED, SIGINT_KEPT, host_plan, host_rows, logged_errors,
                            run_host)

LOOP_OUTPUTS = {"Aero2Plant": ("theta", "psi", "theta_dot", "psi_dot"),
                "IPBSMC": ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi")}
"""The closed loop's outputs compared with the master's columns."""
MASTER_ROW_SHIFT = {"Aero2Plant": 1, "IPBSMC": 0}
"""The host's row k holds every output after step k; the master's row k holds what the
controller sampled at t_k (the plant's outputs before step k) and the controller's outputs
of step k: the host's plant row k is the master's row k + 1."""


# --- every FMU, alone ----------------------------------------------------------------------

@pytest.mark.parametrize("name", [n for n in FMUS if n != "Aero2HIL"])
def test_each_fmu_steps_in_a_host_without_python(host, built_fmus, tmp_path, name):
    """Instantiated, initialised and stepped 50 times at 2 ms with its defaults; every
    Real output finite, nothing logged as an error, exit 0."""
    fmu = built_fmus[name]
    outputs = [(0, v.name) for v in fmu.model_description.modelVariables
               if v.causality == "output" and v.type == "Real"]
    proc = run_host(host, host_plan([fmu], outputs=outputs, run=(0.0, 0.002, 50, 0.1)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = host_rows(proc)
    assert rows.shape == (50, len(outputs))
    assert np.isfinite(rows).all()
    assert not logged_errors(proc), proc.stderr


def test_a_rejected_value_is_an_error_of_its_call_in_a_native_host(host, built_fmus, tmp_path):
    """The status of the call that rejects a value (issue 15 item 2) in a host with no Python:
    the start value lambda_theta = -3 makes fmi2SetReal itself return fmi2Error (the host
    exits 4 at that call), with the slave's message, logged text as text."""
    proc = run_host(host, host_plan([built_fmus["IPBSMC"]], values=[{"lambda_theta": -3.0}],
                            run=(0.0, 0.002, 5, 0.01)), tmp_path)
    assert proc.returncode == 4, proc.stderr
    assert any("lambda_theta = -3.0 rejected" in line for line in logged_errors(proc)), proc.stderr


def test_aero2hil_instantiates_in_a_host_without_python(host, built_fmus, tmp_path):
    """The device FMU needs a device to step: it is instantiated and freed."""
    proc = run_host(host, host_plan([built_fmus["Aero2HIL"]]), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [NO_PYTHON, SIGINT_KEPT]


@pytest.mark.parametrize("leave", [False, True], ids=["freed", "left-at-exit"])
def test_lqr_exits_cleanly(host, built_fmus, tmp_path, leave):
    """LQR imports numpy and scipy (from the build's venv) and aborted native hosts at exit
    (``free(): corrupted unsorted chunks``, 10 of 10 runs): now exit 0, whether the host
    frees its instance or exits with it alive, in each of 3 runs; and the host's SIGINT is
    its own (numpy's import of Python's signal module took it)."""
    fmu = built_fmus["LQR"]
    plan = host_plan([fmu], outputs=[(0, "Vp"), (0, "K_Vp_e_theta")], run=(0.0, 0.002, 100, 0.2),
                 leave=leave)
    for _ in range(3):
        proc = run_host(host, plan, tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert "corrupted" not in proc.stderr
        rows = host_rows(proc)
        assert rows.shape == (100, 2) and rows[0, 1] != 0.0  # K from scipy's Riccati solver


def test_two_fmus_instantiated_at_once_from_two_threads(host, built_fmus, tmp_path):
    """Aero2Plant and IPBSMC, each with its own copy of the loader, instantiated at the same
    moment from two threads (both copies found no CPython and initialised one: the host
    crashed): in each of 5 runs exit 0 and both step."""
    fmus = [built_fmus["Aero2Plant"], built_fmus["IPBSMC"]]
    plan = host_plan(fmus, outputs=[(0, "theta"), (1, "Vp")], run=(0.0, 0.002, 5, 0.1), threads=True)
    for _ in range(5):
        proc = run_host(host, plan, tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert host_rows(proc).shape == (5, 2)
        assert not logged_errors(proc), proc.stderr


def test_calls_without_an_instance_say_error(host, built_fmus, tmp_path):
    """Once pythonfmu's library is loaded, every call with a NULL instance returns fmi2Error
    (pythonfmu's own dereferenced it) and fmi2FreeInstance(NULL) does nothing."""
    proc = run_host(host, host_plan([built_fmus["IPBSMC"]], then=("null-calls 0",)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[1] == "null calls: 0 not fmi2Error"


def test_instantiate_refuses_what_pythonfmu_crashes_on(host, built_fmus, tmp_path):
    """A second fmi2Instantiate with no resource location, with a resources folder that is
    not there, or with no instance name: NULL after one logged line each; the FMU still
    instantiates after them."""
    fmu = built_fmus["IPBSMC"]
    hows = ("null-resources", "no-resources", "null-name", "ok")
    proc = run_host(host, host_plan([fmu], then=tuple(f"instantiate 0 {how}" for how in hows)), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[1:-1] == [f"instantiate {how}: NULL" for how in hows[:3]] + [
        "instantiate ok: instance"]
    resources = f"file://{fmu.unzip_dir}/resources-not-there"
    assert logged_errors(proc) == [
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
    plan = host_plan(fmus, [c.values for c in components], connections,
                 [(names.index(comp), out) for comp, out in outputs],
                 run=(0.0, scenario.step, scenario.steps, scenario.duration))
    proc = run_host(host, plan, tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = host_rows(proc)
    steps = scenario.steps
    assert rows.shape == (steps, len(outputs))
    for column, (comp, name) in enumerate(outputs):
        shift = MASTER_ROW_SHIFT[comp]
        diff = np.abs(rows[:steps - shift, column] - master.columns[name][shift:]).max()
        assert diff <= 1e-12, (name, diff)
    assert np.abs(master.columns["psi"]).max() > 1.5  # the loop moved: psi_ref reaches 1.6 rad


# --- which CPython --------------------------------------------------------------------------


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
