"""The system exported for other FMI tools, run there, against ``python -m cosim``.

``cosim.ssp.export.export_ssp`` writes the undisturbed scenario (shortened to 4 s) as an SSP 1.0
package; libcosim (libcosimpy) and FMPy's ``fmpy.ssp.simulate_ssp`` run it, and FMPy's
``simulate_fmu`` runs a container FMU of the same two FMUs built with
fmu-manipulation-toolbox. Each is compared with the project's master
(:func:`cosim.master.runner.run_scenario`) run with the *same algorithm* and the *same start of the
loop*, because both decide the answer well above round-off:

* Jacobi (libcosim, ``fmpy.ssp``, the container's parallel mode) holds, over [t_k, t_k + h],
  the voltages the controller computed at t_{k-1}; Gauss-Seidel (the master's default, the
  container's sequential mode) the ones of t_k. Over 4 s they differ by 2e-6 rad.
* Over the first step of a Jacobi run the plant holds a voltage nobody computed from a
  measurement: libcosim and the container the controller's output of initialisation, with
  the internal reference evaluated at t0 (0.055 V, 1.87 V here); ``fmpy.ssp`` 0, since it
  starts every connector at 0 and reads no output before its first step. The master's
  Jacobi run with the references as signals also starts from 0 V (its controller is
  initialised while the reference inputs still hold their start value 0); with the internal
  reference set as in the SSP, from the same 0.055 V / 1.87 V as libcosim. The two starts
  differ by up to 2e-5 rad over 4 s.

Compared like with like, what remains is round-off, and the tolerances are those of
``tests/test_libcosim.py``: libcosim counts time in integer nanoseconds and ``fmpy.ssp``
accumulates ``t += h``, so their t_k can differ from the master's t0 + k h by ulps, which
reach the law through the internal reference with a voltage gain of about 1e2 V/rad. Seen:
8e-13 V and 5e-14 rad at most (``fmpy.ssp``); the containers match to the bit.

pythonfmu FMUs of one process share one interpreter; a library is never freed here while
other pythonfmu instances live, except by ``fmpy.ssp.simulate_ssp`` and the master's runs,
which free theirs at the end of each run (nothing to choose there): the libcosim executions
and the container instances are kept until the process ends, and the libcosim test is the
last one here that runs FMUs in this process (the benchmark's test runs them in its own).
"""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from cosim.cli import main as cli_main
from cosim.exceptions import ConfigError
from cosim.master.runner import run_scenario
from cosim.master.system import DIRECT_SYSTEM, Connection, load_system
from cosim.scenarios.scenario import load_scenario
from cosim.ssp import export as ssp_module
from cosim.ssp.container import export_container
from cosim.ssp.export import NS, export_ssp, fmpy_parameter_set, internal_reference_values
from fmu_src.control import GAIN_NAMES, IPBSMCGains

from fmu_helpers import jacobi_direct, libcosim_execution

DURATION = 4.0
ANGLE_ATOL = 1e-11   # rad, rad/s (see the module docstring)
VOLTAGE_ATOL = 1e-9  # V, and the controller's other outputs
PLANT_OUT = ("theta", "psi", "theta_dot", "psi_dot")
VOLTAGES = ("Vp", "Vy")
CONTROLLER_OUT = ("e_theta", "e_psi", "s_theta", "s_psi")
ROOT = Path(__file__).resolve().parent.parent

DIRECT = load_system(DIRECT_SYSTEM)
"""Plant and controller alone: the loop every tool here is compared on."""

_KEEP_ALIVE: list = []
"""libcosim executions and FMPy instances kept to the end of the process (see above)."""


@pytest.fixture(scope="module")
def scenario():
    """The verification scenario, 4 s at 2 ms, on the two FMUs of the direct system (the
    three-FMU system, with the estimator, is tests/test_ssp_estimator.py's)."""
    return load_scenario("verify_undisturbed").with_changes(duration=DURATION, estimator_values={})


@pytest.fixture(scope="module")
def ssp_file(tmp_path_factory, scenario, fmu_dir) -> Path:
    """The exported package."""
    out = tmp_path_factory.mktemp("ssp") / "system.ssp"
    return export_ssp(scenario, DIRECT, fmu_dir, out)


@pytest.fixture(scope="module")
def master(scenario, fmu_dir) -> dict[str, dict[str, np.ndarray]]:
    """The master's runs: Gauss-Seidel and Jacobi as ``python -m cosim`` runs the scenario,
    and Jacobi with the internal reference set as in the SSP."""
    internal = scenario.with_changes(controller_values={**scenario.controller_values,
                                                        **internal_reference_values(scenario)})
    runs = {"gauss-seidel": run_scenario(scenario, DIRECT, fmu_dir=fmu_dir, progress=False),
            "jacobi": run_scenario(scenario, DIRECT, fmu_dir=fmu_dir, progress=False, algorithm="jacobi"),
            "jacobi-internal": run_scenario(internal, DIRECT, fmu_dir=fmu_dir, progress=False,
                                            algorithm="jacobi")}
    for result in runs.values():
        assert result.complete, result.error
    return {name: result.columns for name, result in runs.items()}


def _max_diff(peer: np.ndarray, ref: np.ndarray, shift: int) -> float:
    """max |peer[k] - ref[k + shift]| over the rows both have (at least all but two)."""
    start = max(0, -shift)
    stop = min(len(peer), len(ref) - shift)
    assert stop - start >= len(ref) - 2, (start, stop, len(ref))
    return float(np.abs(np.asarray(peer[start:stop]) - ref[start + shift:stop + shift]).max())


def _assert_matches(peer: dict[str, np.ndarray], ref: dict[str, np.ndarray],
                    shifts: tuple[int, int, int]) -> None:
    """Compare a peer's plant outputs, voltages and other controller outputs with the master's
    columns; ``shifts`` aligns the peer's row k with the master's row k + shift per group."""
    for names, shift, atol in zip((PLANT_OUT, VOLTAGES, CONTROLLER_OUT), shifts,
                                  (ANGLE_ATOL, VOLTAGE_ATOL, VOLTAGE_ATOL)):
        for name in names:
            diff = _max_diff(peer[name], ref[name], shift)
            assert diff <= atol, (name, diff)
    assert np.abs(peer["psi"]).max() > 0.5  # the loop moved: psi_ref reaches 0.55 rad by 4 s


# --- the package ------------------------------------------------------------------------

def _ssd(ssp_file: Path):
    with zipfile.ZipFile(ssp_file) as archive:
        return etree.fromstring(archive.read("SystemStructure.ssd")), archive.namelist()


def test_ssd_is_valid_ssp_1_0(ssp_file):
    """The SSD validates against the SSP 1.0 XSD shipped with FMPy, and each inline
    parameter set against the parameter-values XSD (the SSD schema admits any content there)."""
    import fmpy

    root, names = _ssd(ssp_file)
    schemas = Path(fmpy.__file__).parent / "ssp" / "schema"
    ssd_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureDescription.xsd")))
    assert ssd_schema.validate(root), ssd_schema.error_log
    ssv_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureParameterValues.xsd")))
    sets = root.findall(".//ssd:ParameterValues/ssv:ParameterSet", NS)
    assert len(sets) == 2
    for pset in sets:
        assert ssv_schema.validate(etree.fromstring(etree.tostring(pset))), ssv_schema.error_log
    assert sorted(names) == ["SystemStructure.ssd", "resources/Aero2Plant.fmu",
                             "resources/IPBSMC.fmu"]


def test_ssd_content(ssp_file, scenario):
    """Components, the six loop connections (none of the scenario's signals), the bindings
    of the parameter set, the gains and the internal reference, the experiment."""
    root, _ = _ssd(ssp_file)
    components = {c.get("name"): c for c in root.iterfind(".//ssd:Component", NS)}
    assert {n: c.get("source") for n, c in components.items()} == {
        "IPBSMC": "resources/IPBSMC.fmu", "Aero2Plant": "resources/Aero2Plant.fmu"}
    assert all(c.get("type") == "application/x-fmu-sharedlibrary" for c in components.values())
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector")) for c in root.iterfind(".//ssd:Connection", NS)}
    assert connections == {("Aero2Plant", n, "IPBSMC", n) for n in PLANT_OUT} | {
        ("IPBSMC", n, "Aero2Plant", n) for n in VOLTAGES}

    def bound(component):
        return {p.get("name"): p[0].get("value")
                for p in components[component].iterfind(".//ssv:Parameter", NS)}

    plant, ctrl = bound("Aero2Plant"), bound("IPBSMC")
    assert set(plant) == set(scenario.plant_start_values())
    assert float(plant["Jp"]) == scenario.plant_parameters().Jp
    assert float(ctrl["lambda_theta"]) == scenario.controller_values["lambda_theta"]
    assert float(ctrl["Kpp"]) == scenario.controller_model().Kpp
    assert ctrl["internal_reference"] == "true"
    for axis, ref in (("theta", scenario.reference_theta), ("psi", scenario.reference_psi)):
        for field in ("amplitude", "frequency", "phase", "offset"):
            assert float(ctrl[f"{axis}_ref_{field}"]) == getattr(ref, field)
    experiment = root.find("ssd:DefaultExperiment", NS)
    assert float(experiment.get("startTime")) == 0.0
    assert float(experiment.get("stopTime")) == DURATION
    step = experiment.find(".//osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == scenario.step
    assert step.get("numWorkerThreads") == "0"  # steps in the caller's thread (one GIL)
    # OMSimulator's importer: the system's kind and step from its own annotation, with the
    # 'oms' prefix its parser looks for.
    master = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']"
                       "/oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert float(master.get("stepSize")) == scenario.step
    assert b"<oms:FixedStepMaster " in etree.tostring(root)


def test_disturbed_scenario_is_refused(tmp_path, fmu_dir):
    """No signal source for the noise: refused with the field named, nothing written."""
    out = tmp_path / "d.ssp"
    with pytest.raises(ConfigError, match=r"disturbance\.enabled"):
        export_ssp(load_scenario("disturbed"), DIRECT, fmu_dir, out)
    assert not out.exists()


def test_what_an_ssp_cannot_hold_is_refused(tmp_path, scenario, fmu_dir):
    """A scenario field naming no parameter, and a scenario signal into anything but the
    controller's reference inputs or the plant's disturbance inputs, are errors."""
    with pytest.raises(ConfigError, match=r"'plant\.bogus': Aero2Plant .*has no parameter"):
        export_ssp(scenario.with_changes(plant_values={"bogus": 1.0}), DIRECT, fmu_dir,
                   tmp_path / "a.ssp")
    spec = load_system(DIRECT_SYSTEM)  # a copy: it is changed below
    spec.connections.append(Connection("scenario", "theta_ref", "Aero2Plant", "theta_0"))
    with pytest.raises(ConfigError, match="has no equivalent in an SSP"):
        export_ssp(scenario, spec, fmu_dir, tmp_path / "b.ssp")


def test_invalid_ssd_raises(tmp_path, scenario, fmu_dir, monkeypatch):
    """An SSD that the schema rejects is an error, and no file is written."""
    build = ssp_module.build_ssd

    def broken(*args):
        root = build(*args)
        del root.attrib["version"]
        return root

    monkeypatch.setattr(ssp_module, "build_ssd", broken)
    out = tmp_path / "bad.ssp"
    with pytest.raises(ConfigError, match="not valid SSP 1.0"):
        export_ssp(scenario, DIRECT, fmu_dir, out)
    assert not out.exists()


def test_export_ssp_command(tmp_path, fmu_dir, capsys):
    """``python -m cosim export-ssp``: 0 and a file; a disturbed scenario: 2 and one line."""
    out = tmp_path / "system.ssp"
    assert cli_main(["export-ssp", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    assert zipfile.is_zipfile(out)
    assert cli_main(["export-ssp", "--scenario", "disturbed", "--out", str(tmp_path / "d.ssp"),
                     "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "disturbance.enabled" in err[0]
    # The package is replaced whole: a folder, or a file that is not a package, is refused
    # (notes.txt used to become a zip); an earlier package is replaced; --force replaces any.
    notes = tmp_path / "notes.txt"
    notes.write_text("a lab's notes\n")
    for target, needle in ((tmp_path, "a folder"), (notes, "not an SSP package")):
        assert cli_main(["export-ssp", "--out", str(target), "--fmu-dir", str(fmu_dir)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0] and "Errno" not in err[0]
    assert notes.read_text() == "a lab's notes\n"
    assert cli_main(["export-ssp", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    assert cli_main(["export-ssp", "--out", str(notes), "--force", "--fmu-dir", str(fmu_dir)]) == 0
    assert zipfile.is_zipfile(notes)


def test_build_into_a_file_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert cli_main(["build", "--out", str(blocker)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a file, not a folder" in err[0] and "Errno" not in err[0]


# --- FMPy: fmpy.ssp and the container -----------------------------------------------------

def _fmpy_ssp_columns(result) -> dict[str, np.ndarray]:
    names = {**{n: f"Aero2Plant.{n}" for n in PLANT_OUT},
             **{n: f"IPBSMC.{n}" for n in (*VOLTAGES, *CONTROLLER_OUT)}}
    return {short: result[full] for short, full in names.items()}


def test_fmpy_ssp_matches_master_jacobi(ssp_file, scenario):
    """``fmpy.ssp.simulate_ssp`` (Jacobi: every FMU steps, then the connections are applied;
    connectors start at 0, so its plant holds 0 V over the first step, where the master's
    holds the controller's initial output) against the direct simulation of that loop:
    round-off tolerances of the module docstring. Row k of ``simulate_ssp`` holds the values
    after step k: plant outputs at t_{k+1}, the controller's outputs of its step k."""
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp(str(ssp_file), stop_time=DURATION, step_size=scenario.step,
                          parameter_set=fmpy_parameter_set(ssp_file))
    gains = IPBSMCGains(**{k: v for k, v in scenario.controller_values.items() if k in GAIN_NAMES})
    direct = jacobi_direct(scenario.plant_parameters(), scenario.controller_model(), gains,
                           scenario.reference_theta, scenario.reference_psi, scenario.step,
                           scenario.steps + 1, first_hold=(0.0, 0.0))
    _assert_matches(_fmpy_ssp_columns(result), direct, shifts=(1, 0, 0))


def test_fmpy_ssp_ignores_bindings(ssp_file, scenario):
    """Without ``parameter_set`` the controller keeps its defaults (external references, all
    0), so the loop stays at rest: ``simulate_ssp`` does not apply the SSD's bindings."""
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp(str(ssp_file), stop_time=0.1, step_size=scenario.step)
    assert np.all(result["IPBSMC.Vy"] == 0.0) and np.all(result["Aero2Plant.psi"] == 0.0)


def _run_container(path: Path, unzip_dir: Path, h: float) -> dict[str, np.ndarray]:
    """The container under ``fmpy.simulate_fmu`` on an instance made here and kept alive."""
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    extract(str(path), str(unzip_dir))
    instance = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                         modelIdentifier=md.coSimulation.modelIdentifier, instanceName=path.stem)
    instance.instantiate()
    _KEEP_ALIVE.append(instance)
    result = simulate_fmu(str(unzip_dir), stop_time=DURATION, output_interval=h,
                          model_description=md, fmu_instance=instance)
    return {n: result[f"Aero2Plant.{n}"] for n in PLANT_OUT} | {
        n: result[f"IPBSMC.{n}"] for n in (*VOLTAGES, *CONTROLLER_OUT)}


@pytest.mark.parametrize("sequential", [True, False], ids=["sequential", "parallel"])
def test_container_matches_master(tmp_path, scenario, fmu_dir, master, sequential):
    """A container FMU of both FMUs (fmu-manipulation-toolbox, the scenario's values as start
    values) under FMPy. Sequential mode steps the controller, then the plant with the
    voltages just computed: Gauss-Seidel, against the master's default run. Parallel mode
    steps both from the values of the previous step, the plant starting from the controller's
    output of initialisation: Jacobi, against the master's Jacobi run with the internal
    reference. Round-off tolerances (seen: identical to the bit). Row j of ``simulate_fmu``
    is at t_j (row 0 after initialisation): plant outputs at t_j; the controller's outputs
    of its step j - 1, which is the plant's voltage of step j - 1 (Gauss-Seidel) or j
    (Jacobi)."""
    pytest.importorskip("fmu_manipulation_toolbox")
    path = export_container(scenario, DIRECT, fmu_dir, tmp_path / "Aero2Loop.fmu",
                            sequential=sequential)
    peer = _run_container(path, tmp_path / "unzipped", scenario.step)
    if sequential:
        _assert_matches(peer, master["gauss-seidel"], shifts=(0, -1, -1))
    else:
        _assert_matches(peer, master["jacobi-internal"], shifts=(0, 0, -1))


# --- libcosim (last: its executions live to the end of the process) -----------------------

def test_libcosim_runs_ssp(ssp_file, scenario, master):
    """libcosim's ``CosimExecution.from_ssp_file`` on the package, its step (and no worker
    threads) from the osp annotation, the parameters from the inline bindings (libcosim
    only logs a binding it cannot apply, so they are read back). Fixed-step Jacobi, the
    plant starting from the controller's output of initialisation (the internal reference
    at t0): against the master's Jacobi run with the internal reference, round-off
    tolerances. Row k is read after step k, as for ``simulate_ssp``."""
    pytest.importorskip("libcosimpy")
    execution, observer, index, refs = libcosim_execution(ssp_file, ("Aero2Plant", "IPBSMC"),
                                                          _KEEP_ALIVE)
    plant, ctrl = index["Aero2Plant"], index["IPBSMC"]
    plant_vrs = [refs["Aero2Plant"][n] for n in PLANT_OUT]
    ctrl_names = (*VOLTAGES, *CONTROLLER_OUT)
    ctrl_vrs = [refs["IPBSMC"][n] for n in ctrl_names]
    rows = []
    for _ in range(scenario.steps):
        assert execution.step(), "libcosim step failed"
        rows.append(observer.last_real_values(plant, plant_vrs)
                    + observer.last_real_values(ctrl, ctrl_vrs))
    rows = np.asarray(rows)
    peer = {name: rows[:, i] for i, name in enumerate((*PLANT_OUT, *ctrl_names))}
    assert observer.last_boolean_values(ctrl, [refs["IPBSMC"]["internal_reference"]]) == [True]
    bound = {"theta_ref_amplitude": scenario.reference_theta.amplitude,
             "psi_ref_offset": scenario.reference_psi.offset,
             "gamma_theta": scenario.controller_values["gamma_theta"]}
    read_back = observer.last_real_values(ctrl, [refs["IPBSMC"][n] for n in bound])
    assert read_back == list(bound.values())
    _assert_matches(peer, master["jacobi-internal"], shifts=(1, 1, 0))


# --- the benchmark --------------------------------------------------------------------------

def test_peers_benchmark_prints_its_table(fmu_dir):
    """``benchmarks/peers.py`` runs every peer once on a short scenario and prints its table
    (timings are not checked: they belong to the benchmark)."""
    pytest.importorskip("libcosimpy")
    pytest.importorskip("fmu_manipulation_toolbox")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}  # the tree under test
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "peers.py"), "--repeat", "1",
                          "--duration", "0.2", "--fmu-dir", str(fmu_dir)], env=env,
                         check=False, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, f"exit {run.returncode}\n{run.stdout}\n{run.stderr[-3000:]}"
    lines = run.stdout.splitlines()
    assert any(line.startswith("| tool") for line in lines), run.stdout
    for label in ("cosim master", "direct in-process", "libcosim", "fmpy.ssp", "container"):
        assert any(line.startswith(f"| {label}") for line in lines), (label, run.stdout)
