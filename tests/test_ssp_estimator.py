"""The default three-FMU system (estimator, controller, plant) exported as SSP and run in
libcosim and ``fmpy.ssp``, against the master.

The estimator's ``method`` is what these tools are tried on: a choice parameter, once a
String, which ``fmpy.ssp`` could not set at all and OMSimulator dropped (running the default
``filtered_difference`` instead of the scenario's method, with exit 0). It is an Integer
now, whose codes the model description names; the package binds it as an ``ssv:Integer``.

The scenario is the verification one (ideal sensors: no quantisation, so round-off stays
round-off) with Levant's differentiator, not the estimator's default, so that a tool that
does not apply the binding runs something else. Compared with the master's Jacobi run:

* libcosim runs the same algorithm from the same start, and matches to round-off (seen:
  8e-16 rad, 1e-11 V);
* ``fmpy.ssp`` starts every connector at 0 and initialises each FMU without its inputs, so
  over the first step its plant holds 0 V where the master's holds the controller's
  initial output. That start alone moves the angles by up to 2e-5 rad over 4 s (seen:
  4.4e-6 rad pitch, 1.8e-5 rad yaw); the wrong method moves them by more than 5e-5 rad. The
  angles are compared within :data:`FMPY_ANGLE_ATOL`, between the two.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from cosim.master.runner import run_scenario
from cosim.master.system import load_system
from cosim.scenarios.scenario import load_scenario
from cosim.ssp.export import NS, export_ssp, fmpy_parameter_set

from fmu_helpers import libcosim_execution

DURATION = 4.0
METHOD = "levant"
LEVANT_CODE = 3  # its code in Aero2Estimator's model description (checked below)
ANGLE_ATOL = 1e-11   # rad: libcosim, like with like
VOLTAGE_ATOL = 1e-9  # V
FMPY_ANGLE_ATOL = 3e-5  # rad: fmpy.ssp's start (see the module docstring)
SYSTEM = load_system()

_KEEP_ALIVE: list = []
"""libcosim executions, kept to the end of the process as tests/test_ssp.py keeps its own."""


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("verify_undisturbed").with_changes(
        duration=DURATION, estimator_values={"method": METHOD})


@pytest.fixture(scope="module")
def package(tmp_path_factory, scenario, fmu_dir) -> Path:
    return export_ssp(scenario, SYSTEM, fmu_dir, tmp_path_factory.mktemp("ssp3") / "system.ssp")


def _master(scenario, fmu_dir) -> dict[str, np.ndarray]:
    result = run_scenario(scenario, SYSTEM, fmu_dir=fmu_dir, progress=False, algorithm="jacobi")
    assert result.complete, result.error
    return result.columns


@pytest.fixture(scope="module")
def master(scenario, fmu_dir) -> dict[str, np.ndarray]:
    return _master(scenario, fmu_dir)


def _max_diff(peer: np.ndarray, ref: np.ndarray) -> float:
    """max |peer[k] - ref[k + 1]|: a peer's row k is read after its step k, the master's
    row k + 1 is at t_{k+1}."""
    n = min(len(peer), len(ref) - 1)
    assert n >= len(ref) - 2
    return float(np.abs(np.asarray(peer[:n]) - ref[1:n + 1]).max())


def _angle_diffs(peer: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> list[float]:
    # The plant's outputs are the master's encoder columns (the estimator's inputs).
    return [_max_diff(peer["theta"], ref["theta_enc"]), _max_diff(peer["psi"], ref["psi_enc"])]


def test_the_method_is_bound_as_an_integer(package, fmu_dir):
    """The SSD binds Aero2Estimator.method as ssv:Integer with the code the FMU names."""
    with zipfile.ZipFile(package) as archive:
        root = etree.fromstring(archive.read("SystemStructure.ssd"))
        names = archive.namelist()
    assert "resources/Aero2Estimator.fmu" in names
    (estimator,) = root.iterfind(".//ssd:Component[@name='Aero2Estimator']", NS)
    (method,) = estimator.iterfind(".//ssv:Parameter[@name='method']", NS)
    assert etree.QName(method[0]).localname == "Integer"
    assert method[0].get("value") == str(LEVANT_CODE)
    with zipfile.ZipFile(fmu_dir / "Aero2Estimator.fmu") as fmu:
        md = etree.fromstring(fmu.read("modelDescription.xml"))
    (item,) = md.iterfind(".//Tool[@name='ipbsmc-aero2.choices']/Choices/"
                          f"Variable[@name='method']/Item[@name='{METHOD}']")
    assert item.get("value") == str(LEVANT_CODE)


def test_fmpy_ssp_runs_the_packages_method(package, scenario, master, fmu_dir):
    """``fmpy.ssp.simulate_ssp`` with the package's bindings sets the method (it used to
    refuse the String) and follows the master within its start's difference; the master
    with the estimator's default method is farther from it than that: the comparison sees
    a binding that is not applied."""
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp(str(package), stop_time=DURATION, step_size=scenario.step,
                          parameter_set=fmpy_parameter_set(package))
    peer = {"theta": result["Aero2Plant.theta"], "psi": result["Aero2Plant.psi"]}
    assert np.abs(peer["psi"]).max() > 0.5  # the loop moved
    assert max(_angle_diffs(peer, master)) <= FMPY_ANGLE_ATOL, _angle_diffs(peer, master)
    default = _master(scenario.with_changes(estimator_values={}), fmu_dir)
    assert max(_angle_diffs(peer, default)) > FMPY_ANGLE_ATOL, _angle_diffs(peer, default)


def test_libcosim_runs_the_package_as_the_master(package, scenario, master):
    """libcosim's ``CosimExecution.from_ssp_file`` on the three-FMU package: the method read
    back is the scenario's code, and the plant's angles and the controller's voltages are
    the master's Jacobi run to round-off."""
    pytest.importorskip("libcosimpy")
    execution, observer, index, refs = libcosim_execution(
        package, ("Aero2Plant", "IPBSMC", "Aero2Estimator"), _KEEP_ALIVE)
    rows = []
    for _ in range(scenario.steps):
        assert execution.step(), "libcosim step failed"
        rows.append(observer.last_real_values(index["Aero2Plant"], [refs["Aero2Plant"][n]
                                                                    for n in ("theta", "psi")])
                    + observer.last_real_values(index["IPBSMC"], [refs["IPBSMC"][n]
                                                                  for n in ("Vp", "Vy")]))
    assert observer.last_integer_values(index["Aero2Estimator"],
                                        [refs["Aero2Estimator"]["method"]]) == [LEVANT_CODE]
    rows = np.asarray(rows)
    peer = {name: rows[:, i] for i, name in enumerate(("theta", "psi", "Vp", "Vy"))}
    assert max(_angle_diffs(peer, master)) <= ANGLE_ATOL, _angle_diffs(peer, master)
    for name in ("Vp", "Vy"):
        assert _max_diff(peer[name], master[name]) <= VOLTAGE_ATOL, name
