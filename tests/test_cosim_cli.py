"""End-to-end tests of ``python -m cosim``: the paper's study, its files, and bad input."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR
from cosim.master.system import DEFAULT_SYSTEM
from fmu_helpers import assert_one_line_error, build_stub_controller

REQUIRED_COLUMNS = ("time", "theta", "psi", "theta_ref", "psi_ref", "Vp", "Vy", "e_theta",
                    "e_psi", "s_theta", "s_psi", "dVp", "dVy")


@pytest.fixture(scope="module")
def paper_study(fmu_dir, tmp_path_factory) -> Path:
    """``python -m cosim`` (the default job) run once into a temporary folder."""
    out = tmp_path_factory.mktemp("study")
    assert main(["--out", str(out), "--fmu-dir", str(fmu_dir), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def verification(fmu_dir, tmp_path_factory) -> Path:
    """The verification scenarios (exact model, exact sensing, on the surface) run once:
    ``<out>/verify_undisturbed`` and ``<out>/verify_disturbed``."""
    out = tmp_path_factory.mktemp("verification")
    for case in ("undisturbed", "disturbed"):
        assert _run(fmu_dir, out, "--scenario", f"verify_{case}") == 0
    return out


def _run(fmu_dir: Path, out: Path, *extra: str) -> int:
    return main(["run", "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                 "--no-plots", *extra])


def test_default_job_writes_files_and_columns(paper_study):
    """Both cases write results.csv (with units), metrics.json and the plots."""
    for case in ("undisturbed", "disturbed"):
        folder = paper_study / case
        for name in ("results.csv", "metrics.json", "tracking.png", "errors.png", "voltages.png"):
            assert (folder / name).stat().st_size > 0, f"{case}/{name}"
        header = (folder / "results.csv").read_text().splitlines()[1]
        assert "theta [rad]" in header and "Vp [V]" in header and "time [s]" in header
        columns, status = read_result_csv(folder / "results.csv")
        assert status == "complete"
        assert set(REQUIRED_COLUMNS) <= set(columns)
        assert len(columns["time"]) == 15000
        summary = json.loads((folder / "metrics.json").read_text())
        assert summary["complete"] is True
        assert set(summary["metrics"]) == {"theta", "psi", "theta_measured", "psi_measured",
                                           "Vp", "Vy"}
        # judged on the plant's true state, recorded beside what the controller was given
        assert {"theta_true", "psi_true", "theta_dot_true", "psi_dot_true"} <= set(columns)
    assert (paper_study / "disturbed" / "disturbances.png").is_file()


def test_default_run_meets_its_stated_bounds_on_the_true_state(paper_study):
    """The default study under lab conditions meets the bounds the README states for it,
    judged on the plant's true angles: a start at least 0.05 rad off the reference on each
    axis, settled into the 0.05 rad band within 3 s (the paper: about 2 s), steady-state
    error below 0.05 rad undisturbed and 0.08 rad disturbed after 10 s, |V| within 24 V
    without saturating, pitch within +-0.45 rad; no limit cycle; and the linearised loop keeps
    at least 20 ms of delay margin on each axis. The job prints and writes (checks.json)
    the same verdict as cosim.report.checks gives its metrics."""
    from cosim.report.checks import DEFAULT_BOUNDS, MIN_DELAY_MARGIN, failed_checks

    checks = json.loads((paper_study / "checks.json").read_text())
    assert checks["met"] and checks["margins"]["stable"] and not checks["margins"]["growing"]
    assert min(checks["margins"]["delay_margin_s"].values()) >= MIN_DELAY_MARGIN
    for case, bound in (("undisturbed", 0.05), ("disturbed", 0.08)):
        columns, status = read_result_csv(paper_study / case / "results.csv")
        summary = json.loads((paper_study / case / "metrics.json").read_text())
        m = summary["metrics"]
        for axis in ("theta", "psi"):
            assert abs(columns[f"{axis}_true"][0] - columns[f"{axis}_ref"][0]) >= 0.05, axis
            assert m[axis]["settling_time"] <= 3.0, (case, axis, m[axis]["settling_time"])
            assert m[axis]["steady_state_band"] < bound, (case, axis)
            late = columns["time"] >= 10.0
            e_true = np.abs(columns[f"{axis}_true"] - columns[f"{axis}_ref"])[late]
            assert np.max(e_true) == pytest.approx(m[axis]["steady_state_band"], rel=1e-12)
        assert max(m["Vp"]["peak_abs"], m["Vy"]["peak_abs"]) <= 24.0
        assert m["Vp"]["saturated_fraction"] == 0 and m["Vy"]["saturated_fraction"] == 0
        assert np.max(np.abs(columns["theta_true"])) < 0.45
        assert summary["parameter_set"] == "aero2_hifi"
        assert summary["controller_parameter_set"] == "aero2"
        flat = {f"{g}.{k}": v for g, d in m.items() if isinstance(d, dict) for k, v in d.items()}
        assert DEFAULT_BOUNDS[case].steady == bound and failed_checks(DEFAULT_BOUNDS[case], flat) == []
        assert checks["failed"][case] == []


def test_default_disturbance_is_ten_percent_of_the_peak_voltage(paper_study):
    """The paper's 10 % made exact: 3 std of the noise = 10 % of each motor's peak |V| in
    the undisturbed run (the calibration is that run); metrics.json sets it against gamma."""
    calm, _ = read_result_csv(paper_study / "undisturbed" / "results.csv")
    summary = json.loads((paper_study / "disturbed" / "metrics.json").read_text())
    for std, volt in zip(summary["disturbance_std_V"], ("Vp", "Vy")):
        assert 3 * std == pytest.approx(0.1 * np.max(np.abs(calm[volt])), rel=1e-12)
    report = summary["disturbance"]
    assert report["given_as"] == "0.1 x peak"
    assert 0 < report["theta"]["torque_std_over_gamma"] < 1


def test_undisturbed_verification_tracks_within_bound(verification):
    """On the aero2 set with a perfect controller model, starting on s = 0, tracking is exact
    up to the 2 ms sample-and-hold: |e| stays below 1e-4 rad (measured 1.1e-6), 100 times
    inside the paper's 0.05 rad, without saturating and with pitch inside +-0.45 rad."""
    columns, _ = read_result_csv(verification / "verify_undisturbed" / "results.csv")
    for axis in ("theta", "psi"):
        assert np.max(np.abs(columns[axis] - columns[f"{axis}_ref"])) < 1e-4
    assert np.max(np.abs(columns["theta"])) < 0.45
    assert np.max(np.abs(columns["Vp"])) < 24 and np.max(np.abs(columns["Vy"])) < 24


def test_true_state_is_recorded_at_the_time_of_its_row(verification):
    """With exact sensing the controller's angles and rates are the plant's state: the true
    columns of row k are the state at t_k (the plant's outputs before its step k), equal to
    them to the bit, and the rate-estimate error is 0."""
    columns, _ = read_result_csv(verification / "verify_undisturbed" / "results.csv")
    for name in ("theta", "psi", "theta_dot", "psi_dot"):
        assert np.array_equal(columns[f"{name}_true"], columns[name]), name
    metrics = json.loads((verification / "verify_undisturbed" / "metrics.json").read_text())["metrics"]
    assert metrics["theta"]["rate_error_rms"] == 0 and metrics["psi"]["rate_error_rms"] == 0
    assert metrics["theta"]["rmse"] == metrics["theta_measured"]["rmse"] < 1e-5


@pytest.mark.parametrize("case", ["undisturbed", "disturbed"])
def test_master_agrees_with_direct_simulation(verification, case):
    """The cosim master's co-simulation of the FMUs (the estimator passing the exact rates
    through) equals the direct in-process simulation of the same fmu_src code with the same
    step scheme, to round-off (measured: 0)."""
    from cosim.scenarios.scenario import load_scenario
    from fmu_src.simulation import simulate_closed_loop

    columns, _ = read_result_csv(verification / f"verify_{case}" / "results.csv")
    summary = json.loads((verification / f"verify_{case}" / "metrics.json").read_text())
    std = tuple(summary["disturbance_std_V"]) if summary["disturbance_std_V"] else None
    direct = simulate_closed_loop(load_scenario(f"verify_{case}").closed_loop_case(std))
    for name in ("theta", "psi", "theta_dot", "psi_dot", "Vp", "Vy", "s_theta", "e_psi", "dVp"):
        np.testing.assert_allclose(columns[name], direct[name], rtol=0, atol=1e-12, err_msg=name)


def test_verification_noise_is_ten_percent_of_undisturbed_rms(verification):
    """The disturbance std is 10% of the RMS of the undisturbed voltage of each axis."""
    calm, _ = read_result_csv(verification / "verify_undisturbed" / "results.csv")
    summary = json.loads((verification / "verify_disturbed" / "metrics.json").read_text())
    for std, volt in zip(summary["disturbance_std_V"], ("Vp", "Vy")):
        assert std == pytest.approx(0.1 * np.sqrt(np.mean(calm[volt] ** 2)), rel=1e-12)
    noisy, _ = read_result_csv(verification / "verify_disturbed" / "results.csv")
    assert np.std(noisy["dVp"]) == pytest.approx(summary["disturbance_std_V"][0], rel=0.25)


def _scenario_copy(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}_edited.toml"
    path.write_text(text.replace(old, new))
    return path


def test_a_baseline_run_meets_the_noise_of_the_own_controller(fmu_dir, tmp_path):
    """``run --controller LQR`` calibrates the noise on IPBSMC, as compare does: the same
    standard deviations as IPBSMC's own run, and metrics.json says on what."""
    short = _scenario_copy(tmp_path, "disturbed", "duration = 30.0", "duration = 2.0")
    stds = {}
    for controller in ("IPBSMC", "LQR"):
        out = tmp_path / controller
        assert _run(fmu_dir, out, "--scenario", str(short), "--controller", controller) == 0
        summary = json.loads((out / "disturbed" / "metrics.json").read_text())
        stds[controller] = summary["disturbance_std_V"]
        assert summary["disturbance"]["calibrated_on"] == "IPBSMC"
    assert stds["LQR"] == pytest.approx(stds["IPBSMC"], rel=1e-12)


def test_disturbed_reproducible_from_seed(fmu_dir, tmp_path):
    """The same seed gives the same run to the bit; another seed gives another."""
    short = _scenario_copy(tmp_path, "disturbed", "duration = 30.0", "duration = 3.0")
    other = tmp_path / "disturbed_seed2.toml"
    other.write_text(short.read_text().replace("seed = 1", "seed = 2"))
    runs = []
    for i, scenario in enumerate((short, short, other)):
        assert _run(fmu_dir, tmp_path / f"r{i}", "--scenario", str(scenario)) == 0
        runs.append(read_result_csv(tmp_path / f"r{i}" / "disturbed" / "results.csv")[0])
    assert np.array_equal(runs[0]["dVp"], runs[1]["dVp"])
    assert np.array_equal(runs[0]["theta"], runs[1]["theta"])
    assert not np.array_equal(runs[0]["dVp"], runs[2]["dVp"])
    assert not np.array_equal(runs[0]["theta"], runs[2]["theta"])


def test_preset_paper_warns_and_shows_both_limits(fmu_dir, tmp_path, capsys):
    """Table 1 as printed: a clear warning, ~2000 V without a limit, a fall with 24 V."""
    short = _scenario_copy(tmp_path, "verify_undisturbed", "duration = 30.0", "duration = 5.0")
    assert _run(fmu_dir, tmp_path / "p", "--scenario", str(short), "--preset", "paper") == 0
    err = capsys.readouterr().err
    assert "not physically realisable" in err and "1962 V" in err  # 0.0061*4.7*9.81*0.1674/(0.0032*0.0061+0.0014*0.0032)
    unlimited, _ = read_result_csv(next((tmp_path / "p").glob("*unlimited")) / "results.csv")
    limited, _ = read_result_csv(next((tmp_path / "p").glob("*24V")) / "results.csv")
    assert np.max(np.abs(unlimited["Vp"])) > 1500
    assert np.max(np.abs(unlimited["theta"] - unlimited["theta_ref"])) < 0.05
    assert np.max(np.abs(limited["Vp"])) <= 24.0
    assert np.min(limited["theta"]) < -1.0  # it falls


def test_missing_fmu(fmu_dir, tmp_path, capsys):
    missing = tmp_path / "nowhere.fmu"
    assert _run(fmu_dir, tmp_path, "--scenario", "undisturbed", "--plant", str(missing)) == 2
    assert_one_line_error(capsys, str(missing), "not found")


def test_corrupt_fmu(fmu_dir, tmp_path, capsys):
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes(b"this is not a zip archive")
    assert _run(fmu_dir, tmp_path, "--scenario", "undisturbed", "--controller", str(corrupt)) == 2
    assert_one_line_error(capsys, str(corrupt), "not a readable FMU")


def _system_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_SYSTEM.read_text()
    assert old in text
    path = tmp_path / "system.toml"
    path.write_text(text.replace(old, new).replace('fmu = "IPBSMC"', f'fmu = "{tmp_path}/IPBSMC.fmu"')
                    .replace('fmu = "Aero2Plant"', f'fmu = "{tmp_path}/Aero2Plant.fmu"'))
    return path


@pytest.fixture()
def fmus_here(fmu_dir, tmp_path):
    for name in ("IPBSMC.fmu", "Aero2Plant.fmu"):
        (tmp_path / name).write_bytes((fmu_dir / name).read_bytes())
    return tmp_path


def test_connection_to_unknown_variable(fmu_dir, fmus_here, capsys):
    system = _system_copy(fmus_here, '"Aero2Estimator.theta -> IPBSMC.theta"',
                          '"Aero2Plant.thetaX -> IPBSMC.theta"')
    assert _run(fmu_dir, fmus_here, "--scenario", "undisturbed", "--system", str(system)) == 2
    assert_one_line_error(capsys, str(system), "Aero2Plant.thetaX -> IPBSMC.theta", "thetaX")


def test_connection_unit_mismatch(fmu_dir, fmus_here, capsys):
    system = _system_copy(fmus_here, '"Aero2Estimator.theta -> IPBSMC.theta"',
                          '"Aero2Plant.theta_dot -> IPBSMC.theta"')
    assert _run(fmu_dir, fmus_here, "--scenario", "undisturbed", "--system", str(system)) == 2
    assert_one_line_error(capsys, str(system), "unit mismatch", "rad/s -> rad")


@pytest.mark.parametrize("old, new, field", [
    ("duration = 30.0", "duration = 30.0\nspeed = 3", "speed"),
    ("duration = 30.0", 'duration = "long"', "duration"),
    ("amplitude = 0.2", "amplitude = 0.2\nwobble = 1", "reference.theta.wobble"),
    ("lambda_theta = 3.0", "lambda_thetaa = 3.0", "controller.lambda_thetaa"),
    ("step = 0.002", "step = -0.002", "step"),
    ('parameter_set = "aero2"', 'parameter_set = "aero3"', "aero3"),
])
def test_bad_scenario_field(fmu_dir, tmp_path, capsys, old, new, field):
    scenario = _scenario_copy(tmp_path, "verify_undisturbed", old, new)
    assert _run(fmu_dir, tmp_path / "out", "--scenario", str(scenario)) == 2
    line = assert_one_line_error(capsys, field)
    if field != "aero3":
        assert str(scenario) in line


@pytest.mark.parametrize("old, new, field", [
    ('method = "levant"', 'method = "levant"\ncutoff_hz = -1.0', "cutoff_hz"),
    ('method = "levant"', 'method = "kalman"\nprocess_std_V = 0.0', "process_std_V"),
    ('method = "levant"', 'method = "magic"', "method"),
    # an estimator model without yaw torque authority: the Kalman filter cannot be stable
    ('method = "levant"', 'method = "kalman"\nKyp = 0.0\nKyy = 0.0', "unstable"),
    ("[plant]", "[plant]\ntheta_0 = 3.0", "theta_0"),
    ("[plant]", "[plant]\npsi_dot_0 = -1e9", "psi_dot_0"),
])
def test_bad_estimator_or_initial_state_is_refused_before_any_step(fmu_dir, tmp_path, capsys,
                                                                    old, new, field):
    scenario = _scenario_copy(tmp_path, "undisturbed", old, new)
    out = tmp_path / "out"
    assert _run(fmu_dir, out, "--scenario", str(scenario)) == 2
    assert_one_line_error(capsys, field)
    assert not list(out.rglob("results.csv"))


def test_invalid_parameter_value_is_named(fmu_dir, tmp_path, capsys):
    """A physical parameter the FMU rejects: the FMU's own message reaches the user."""
    scenario = _scenario_copy(tmp_path, "undisturbed", "[plant]", "[plant]\nJp = -1.0")
    assert _run(fmu_dir, tmp_path / "out", "--scenario", str(scenario)) == 2
    assert_one_line_error(capsys, "Jp")


def test_negative_step_option(fmu_dir, tmp_path, capsys):
    assert _run(fmu_dir, tmp_path, "--scenario", "undisturbed", "--step", "-0.001") == 2
    assert_one_line_error(capsys, "--step")




def test_fmu_failure_mid_run_keeps_results(fmu_dir, tmp_path, capsys):
    """An FMU that discards at t = 0.5 s: exit 1, message names it and the time, the 250
    steps before are on disk marked incomplete."""
    fmu = build_stub_controller(
        tmp_path, "FaultyController", "returns fmi2Discard from doStep at t >= 0.5 s",
        "        if current_time >= 0.5:\n"
        "            self.log(\"sensor fault injected by the test\", Fmi2Status.error)\n"
        "            return False", volts=1.0)
    scenario = tmp_path / "plain.toml"
    scenario.write_text("duration = 2.0\n[reference.theta]\namplitude = 0.1\n")
    out = tmp_path / "out"
    assert _run(fmu_dir, out, "--scenario", str(scenario), "--controller", str(fmu)) == 1
    assert_one_line_error(capsys, "IPBSMC", "t = 0.5 s", "discard", "incomplete",
                           "sensor fault injected by the test")
    columns, status = read_result_csv(out / "plain" / "results.csv")
    assert status.startswith("incomplete")
    assert len(columns["time"]) == 250
    summary = json.loads((out / "plain" / "metrics.json").read_text())
    assert summary["complete"] is False and "t = 0.5 s" in summary["error"]


def test_help_on_every_command():
    for args in ([], ["run"], ["build"], ["emulator"], ["study"], ["tune"], ["compare"], ["export-ssp"]):
        proc = subprocess.run([sys.executable, "-m", "cosim", *args, "--help"],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0 and "usage:" in proc.stdout


def test_debug_shows_traceback(fmu_dir, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cosim", "--debug", "run", "--scenario",
                           "nonexistent_scenario", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" in proc.stderr


def test_build_command_writes_every_fmu(tmp_path, capsys):
    """``python -m cosim build --out DIR``: every project FMU, each line naming its file."""
    from cosim.fmus.build import FMUS
    assert main(["build", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    for name in FMUS:
        assert (tmp_path / f"{name}.fmu").stat().st_size > 0 and f"built {name}" in printed


def test_build_after_fmus_ran_in_this_process(fmu_dir, tmp_path):
    """A loaded FMU puts its bundled pythonfmu (without binaries) on sys.path: an FMU built
    afterwards in the same process must still get its binaries. In a fresh interpreter, as
    `python -m cosim compare` meets it (this test process imported pythonfmu long ago)."""
    script = (
        "import sys, zipfile\n"
        "from pathlib import Path\n"
        "from cosim.fmus.build import build_fmu\n"
        "from cosim.master.runner import run_scenario\n"
        "from cosim.scenarios.scenario import load_scenario\n"
        "from cosim.master.system import load_system\n"
        f"run_scenario(load_scenario('undisturbed').with_changes(duration=0.1), load_system(), "
        f"Path({str(fmu_dir)!r}), progress=False)\n"
        "assert 'pythonfmu' in sys.modules\n"
        f"print(zipfile.ZipFile(build_fmu('SMC', Path({str(tmp_path)!r}))).namelist())\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "binaries/linux64/SMC.so" in proc.stdout


def test_fmu_of_other_sources_is_built_again(fmu_dir, tmp_path):
    """An FMU in --fmu-dir built from other sources (an older checkout: here its fingerprint
    is rewritten; or one from before fingerprints: none) is rebuilt before a run, not run."""
    import shutil
    import zipfile

    from cosim.fmus.build import FINGERPRINT, is_current, source_fingerprint
    from cosim.fmus.lookup import resolve_fmu

    fresh = fmu_dir / "Aero2Plant.fmu"
    assert is_current(fresh, "Aero2Plant")
    assert not is_current(fmu_dir / "IPBSMC.fmu", "Aero2Plant")  # another FMU's sources
    for case, fingerprint in (("older", "0" * 64), ("unmarked", None)):
        folder = tmp_path / case
        folder.mkdir()
        stale = folder / "Aero2Plant.fmu"
        with zipfile.ZipFile(fresh) as src, zipfile.ZipFile(stale, "w") as dst:
            for item in src.infolist():
                if item.filename != f"resources/{FINGERPRINT}":
                    dst.writestr(item, src.read(item))
            if fingerprint is not None:
                dst.writestr(f"resources/{FINGERPRINT}", fingerprint)
        assert not is_current(stale, "Aero2Plant")
        assert resolve_fmu("Aero2Plant", folder) == stale
        assert is_current(stale, "Aero2Plant"), case
        with zipfile.ZipFile(stale) as archive:
            assert archive.read(f"resources/{FINGERPRINT}").decode().strip() == source_fingerprint("Aero2Plant")
        shutil.rmtree(folder)


def test_metrics_json_is_strict_json_with_each_undefined_figure_explained(fmu_dir, tmp_path):
    """A run shorter than its steady window cannot give the steady figures: metrics.json
    has null for each (a bare NaN is not JSON) and says why under 'undefined'."""
    text = (SCENARIO_DIR / "undisturbed.toml").read_text()
    assert "duration = 30.0" in text
    scenario = tmp_path / "short.toml"
    scenario.write_text(text.replace("duration = 30.0", "duration = 2.0"))
    assert _run(fmu_dir, tmp_path / "out", "--scenario", str(scenario)) == 0

    def refuse(constant):
        raise ValueError(f"{constant} in metrics.json")

    data = json.loads((tmp_path / "out" / "undisturbed" / "metrics.json").read_text(),
                      parse_constant=refuse)
    assert data["metrics"]["theta"]["steady_state_band"] is None
    assert "steady window" in data["undefined"]["metrics.theta.steady_state_band"]
    assert "before 15 s" in data["undefined"]["max_abs_error_after_15s.psi"]
    assert data["metrics"]["theta"]["iae"] > 0 and "metrics.theta.iae" not in data["undefined"]
