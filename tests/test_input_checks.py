"""Input that used to crash, hang or compute garbage is refused before anything runs, with
one line naming the file and the field (or option) and exit 2 (issue 16's probes)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.exceptions import ConfigError
from cosim.master.system import DEFAULT_SYSTEM, load_system
from cosim.report.run_folder import LOCK_FILE
from cosim.scenarios.scenario import SCENARIO_DIR
from cosim.studies.file import load_study


def _copy(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}_edited.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _refused(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    line = err.splitlines()[-1]
    assert line.startswith("error:")
    for needle in needles:
        assert needle in line, line
    return line


@pytest.mark.parametrize("name, old, new, needle", [
    ("verify_undisturbed", "duration = 30.0", "duration = inf", "duration"),
    ("verify_undisturbed", "duration = 30.0", "duration = 2e6", "COSIM_MAX_STEPS"),
    ("verify_undisturbed", "step = 0.002", "step = 5e-324", "COSIM_MAX_STEPS"),
    ("verify_undisturbed", "step = 0.002", "step = 1e-12", "COSIM_MAX_STEPS"),
    ("verify_undisturbed", "steady_state_from = 10.0", "steady_state_from = nan", "steady_state_from"),
    ("verify_undisturbed", 'name = "verify_undisturbed"', 'name = "../.."', "'name'"),
    ("verify_disturbed", "seed = 1", "seed = -1", "disturbance.seed"),
    ("verify_disturbed", "sample_time = 0.1 ", "sample_time = 1e-300 ", "sample_time"),
    ("verify_undisturbed", "[plant]", "[plant]\nmax_substep = 1e-300", "max_substep"),
    ("verify_undisturbed", "[plant]", "[plant]\ncounts_pitch = 4294967296", "counts_pitch"),
    ("verify_undisturbed", "[plant]", "[plant]\ntheta_0 = 1e308", "theta_0"),
    # the model description's types are the file's: a Boolean is no Real, -1 no Boolean
    ("verify_undisturbed", "lambda_theta = 3.0", "lambda_theta = true", "the variable is Real"),
    ("verify_undisturbed", "lambda_theta = 3.0", "lambda_theta = 1" + "0" * 400, "beyond the range"),
    ("verify_undisturbed", "lambda_theta = 3.0", "use_sign = -1\nlambda_theta = 3.0", "is Boolean"),
    # a controller's name mistyped would drop the [controller] gains from the run unsaid
    ("undisturbed", 'gains_for = "IPBSMC"', 'gains_for = "IPBSMc"', "nearest is 'IPBSMC'"),
    # a scenario's own numbers: a 401-digit integer was an OverflowError traceback
    ("verify_undisturbed", "duration = 30.0", "duration = 1" + "0" * 400, "401 digits"),
    ("verify_disturbed", "sample_time = 0.1 ", "sample_time = 1" + "0" * 400 + " ", "sample_time"),
    ("verify_disturbed", "[disturbance]", "[disturbance]\nstd = [1" + "0" * 400 + ", 0.1]",
     "disturbance.std"),
    ("verify_disturbed", "[disturbance]", "[disturbance]\nstd = [true, false]", "disturbance.std"),
    # a typo names the key it meant: a missing field, an unknown one
    ("verify_undisturbed", "duration = 30.0", "duraton = 30.0", "'duraton': a typo?"),
    ("verify_undisturbed", "duration = 30.0", "duration = 30.0\nsteps = 3",
     "did you mean 'step'?"),
    ("verify_undisturbed", "[plant]", "[plant]\ntheta_stp = 0.3", "did you mean 'theta_stop'?"),
    ("verify_undisturbed", "lambda_theta = 3.0", "lamda_theta = 3.0",
     "did you mean 'lambda_theta'?"),
])
def test_bad_scenario_values_are_refused(fmu_dir, tmp_path, capsys, name, old, new, needle):
    scenario = _copy(tmp_path, name, old, new)
    out = tmp_path / "out"
    _refused(capsys, ["run", "--scenario", str(scenario), "--fmu-dir", str(fmu_dir), "--out",
                      str(out), "--no-progress", "--no-plots"], needle, scenario.name)
    assert not list(out.rglob("results.csv"))


@pytest.mark.parametrize("step", ["inf", "100", "1e-9", "0.7"])
def test_bad_step_option_is_refused(fmu_dir, tmp_path, capsys, step):
    """The line names the option, not the scenario file's own step."""
    _refused(capsys, ["run", "--scenario", "verify_undisturbed", "--step", step, "--fmu-dir",
                      str(fmu_dir), "--out", str(tmp_path), "--no-progress"], f"--step {float(step):g}")


@pytest.mark.parametrize("duration, needle", [("inf", "finite"), ("2e6", "COSIM_MAX_STEPS")])
def test_a_study_duration_is_refused_naming_the_study_file(tmp_path, capsys, duration, needle):
    study = tmp_path / "long_study.toml"
    study.write_text(f'name = "d"\nscenario = "disturbed"\nduration = {duration}\n'
                     '[grid]\n"disturbance.seed" = [1, 2]\n')
    _refused(capsys, ["study", str(study), "--out", str(tmp_path / "out")], needle,
             "long_study.toml: field 'duration'")
    assert not (tmp_path / "out").exists()


def test_toml_nested_too_deep_is_one_line(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    _refused(capsys, ["run", "--scenario", str(path)], str(path), "nested too deeply")


@pytest.mark.parametrize("grid, needle", [
    ("{ start = 1.0, stop = inf, step = 1.0 }", ".stop"),
    ("{ start = nan, stop = 2.0, step = 1.0 }", ".start"),
    ("{ start = 1.0, stop = 2.0, step = 1e-300 }", "more than the 1,000,000 runs"),
    ("{ start = 1.0, stop = 2.0, num = 1000000000000 }", ".num"),
    ("{ start = 1" + "0" * 400 + ", stop = 2.0, num = 3 }", "start' is an integer of 401 digits"),
    ("{ start = 1.0, stop = 2.0, num = 1" + "0" * 400 + " }", "401 chars"),  # not echoed whole
])
def test_bad_grid_is_refused_before_anything_is_allocated(tmp_path, grid, needle):
    path = tmp_path / "study.toml"
    path.write_text(f'name = "g"\nscenario = "verify_disturbed"\n[grid]\n"IPBSMC.phi" = {grid}\n')
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(".", r"\.")):
        load_study(path)


@pytest.mark.parametrize("body, needle", [
    ('[monte_carlo]\ncount = 2\nseed = -1\n[monte_carlo.parameters]\n'
     '"IPBSMC.phi" = { distribution = "uniform", low = 0.1, high = 0.2 }\n', "monte_carlo.seed"),
    ('[monte_carlo]\ncount = 2\n[monte_carlo.parameters]\n'
     '"IPBSMC.phi" = { distribution = "uniform", low = 0.1, high = inf }\n', ".high"),
    # these were OverflowError tracebacks in the draw
    ('[monte_carlo]\ncount = 2\n[monte_carlo.parameters]\n'
     '"IPBSMC.phi" = { distribution = "uniform", relative = 1e308 }\n', ".relative': at most 1"),
    ('[monte_carlo]\ncount = 2\n[monte_carlo.parameters]\n'
     '"IPBSMC.phi" = { distribution = "normal", relative = 1e308 }\n', ".relative': at most 10"),
    ('[monte_carlo]\ncount = 2\n[monte_carlo.parameters]\n'
     '"IPBSMC.phi" = { distribution = "uniform", low = -1e308, high = 1e308 }\n',
     "'high' - 'low' must be a finite number"),
])
def test_bad_monte_carlo_is_refused(tmp_path, body, needle):
    path = tmp_path / "study.toml"
    path.write_text(f'name = "m"\nscenario = "verify_disturbed"\n{body}')
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_study(path)


@pytest.mark.parametrize("old, new, needle", [
    ('order = ["Aero2Estimator", "IPBSMC", "Aero2Plant"]', 'order = ["IPBSMC", 2]', "'order'"),
    ('connections = [\n', 'connections = [\n    1,\n', "'connections'"),
    ('order = ["Aero2Estimator", "IPBSMC", "Aero2Plant"]',
     'order = ["Aero2Estimator", "IPBSMC", "Aero2Plant", "Extra"]', "connected to nothing"),
    ('[components.IPBSMC]', '[components."/some/absolute/path"]\nfmu = "PID"\n\n[components.IPBSMC]',
     "plain name"),
    # these started, then failed with a KeyError
    ('"IPBSMC.Vp -> Aero2Plant.Vp",', '"IPBSMC.Vp -> scenario.dVp",', "is a source only"),
])
def test_bad_system_file_is_refused(tmp_path, old, new, needle):
    text = DEFAULT_SYSTEM.read_text()
    assert old in text
    path = tmp_path / "system.toml"
    extra = '\n[components.Extra]\nfmu = "PID"\n' if '"Extra"' in new else ""
    path.write_text(text.replace(old, new, 1) + extra)
    with pytest.raises(ConfigError, match=needle):
        load_system(path)


def test_a_system_with_two_plants_is_refused(tmp_path):
    """Two components of the plant's FMU: it started, then failed with KeyError 'theta'."""
    path = tmp_path / "system.toml"
    path.write_text('plant = "P"\ncontroller = "C"\nconnections = ["C.Vp -> P.Vp", '
                    '"C.Vy -> Q.Vy", "P.theta -> C.theta"]\n[components.P]\n'
                    'fmu = "Aero2Plant"\n[components.Q]\nfmu = "Aero2Plant"\n'
                    '[components.C]\nfmu = "IPBSMC"\n')
    with pytest.raises(ConfigError, match="'P', 'Q' are all the plant's FMU"):
        load_system(path)


def test_a_system_with_no_connections_is_refused(tmp_path):
    path = tmp_path / "system.toml"
    path.write_text('plant = "P"\ncontroller = "C"\nconnections = []\n'
                    '[components.P]\nfmu = "Aero2Plant"\n[components.C]\nfmu = "IPBSMC"\n')
    with pytest.raises(ConfigError, match="connected to nothing"):
        load_system(path)


def test_a_failed_write_leaves_the_old_file_and_no_partial_one(tmp_path):
    from cosim.master.results_file import replace_atomically

    path = tmp_path / "results.csv"
    path.write_text("# status: complete\nold\n")

    def half_then_fail(handle):
        handle.write("# status: complete\nnew, cut short")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        replace_atomically(path, half_then_fail)
    assert path.read_text() == "# status: complete\nold\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]


def test_an_earlier_runs_files_are_gone_before_a_run_that_fails(fmu_dir, tmp_path, capsys):
    """The out folder held an older run's "complete" files; this run fails at initialisation
    (an unstable observer): none of the old files is left to be taken for this run's."""
    out = tmp_path / "out" / "undisturbed"  # where this scenario's run writes
    out.mkdir(parents=True)
    for name in ("results.csv", "metrics.json", "tracking.png"):
        (out / name).write_text("# status: complete\n" if name.endswith(".csv") else "{}")
    scenario = _copy(tmp_path, "undisturbed", 'method = "levant"',
                     'method = "kalman"\nKyp = 0.0\nKyy = 0.0')
    _refused(capsys, ["run", "--scenario", str(scenario), "--fmu-dir", str(fmu_dir), "--out",
                      str(out.parent), "--no-progress"], "unstable")
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # what the run claimed it by


def test_an_unwritable_out_is_found_before_the_first_step(fmu_dir, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _refused(capsys, ["run", "--scenario", "verify_undisturbed", "--fmu-dir", str(fmu_dir),
                      "--out", str(blocker / "out"), "--no-progress"], "a_file", "--out ")


@pytest.mark.parametrize("command", [["study", "noise_seeds"], ["tune", "tune_ipbsmc"],
                                     ["compare", "--scenarios", "undisturbed", "--seeds", "1"]])
def test_study_tune_and_compare_refuse_an_unwritable_out_in_one_line(tmp_path, capsys, command):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _refused(capsys, [*command, "--out", str(blocker / "out")], "--out ", "a_file")


DIRECT = str(DEFAULT_SYSTEM.with_name("aero2_ipbsmc_direct.toml"))


def test_the_pass_through_estimator_runs_on_the_two_fmu_system(fmu_dir, tmp_path):
    # What wiring the plant to the controller already does: verify_undisturbed asks for it.
    path = _copy(tmp_path, "verify_undisturbed", "duration = 30.0", "duration = 0.1")
    assert main(["run", "--scenario", str(path), "--system", DIRECT, "--fmu-dir", str(fmu_dir),
                 "--out", str(tmp_path / "out"), "--no-plots", "--no-progress"]) == 0


def test_another_estimator_on_the_two_fmu_system_is_refused(fmu_dir, tmp_path, capsys):
    path = _copy(tmp_path, "verify_undisturbed", 'method = "rate_channels"', 'method = "levant"')
    _refused(capsys, ["run", "--scenario", str(path), "--system", DIRECT, "--fmu-dir",
                      str(fmu_dir), "--out", str(tmp_path / "out"), "--no-plots"],
             "table [estimator]", "has no estimator component")


@pytest.mark.parametrize("value", ["abc", "0", "-5", "1e3"])
def test_a_bad_max_steps_variable_is_one_line(fmu_dir, tmp_path, capsys, monkeypatch, value):
    """$COSIM_MAX_STEPS is read when a scenario is checked: a bad value names the variable
    (it was a ValueError traceback at import)."""
    monkeypatch.setenv("COSIM_MAX_STEPS", value)
    _refused(capsys, ["run", "--scenario", "verify_undisturbed", "--fmu-dir", str(fmu_dir),
                      "--out", str(tmp_path), "--no-progress"], "$COSIM_MAX_STEPS", repr(value))


@pytest.mark.parametrize("option", ["--scenario", "--emulator-preset"])
def test_an_oversized_file_is_refused_before_it_is_read(fmu_dir, tmp_path, capsys, option):
    """A 17 MiB 'scenario' or parameter set (sparse: no time to write) is one line, at once
    (a 1 GiB file took 20 s and 2.1 GB before)."""
    big = tmp_path / "big.toml"
    with big.open("wb") as handle:
        handle.truncate(17 * 2 ** 20)
    argv = ["run", "--scenario", str(big)] if option == "--scenario" else \
        ["run", "--scenario", "verify_undisturbed", "--plant", "hil", option, str(big)]
    _refused(capsys, [*argv, "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "out"),
                      "--no-progress"], "17 MiB", "big.toml")


def test_a_401_digit_number_in_a_parameter_set_is_one_line(tmp_path, capsys):
    preset = tmp_path / "unit.toml"
    preset.write_text("Jp = 1" + "0" * 400 + "\n")
    _refused(capsys, ["emulator", "--port", "0", "--preset", str(preset)], "Jp", "beyond the range")


@pytest.mark.parametrize("gains, needle", [
    ("[controller]\nlambda_theta = true\n", "the variable is Real"),  # refused by its type
    ("[controller]\nlambda_theta = -3.0\n", "must be >= 0"),  # refused by the FMU at its start
])
def test_a_refused_gains_file_is_named_and_leaves_no_folder(fmu_dir, tmp_path, capsys, gains,
                                                          needle):
    """The error names the gains file, not the scenario it was laid over, and the run's
    folder (and the --out folder it would have made) is not left behind empty."""
    path = tmp_path / "gains.toml"
    path.write_text(gains)
    out = tmp_path / "out" / "deeper"
    _refused(capsys, ["run", "--scenario", "undisturbed", "--gains", str(path), "--fmu-dir",
                      str(fmu_dir), "--out", str(out), "--no-progress", "--no-plots"],
             needle, f"{path}: field 'controller.lambda_theta'")
    assert not (tmp_path / "out").exists()


def test_a_non_finite_recorded_value_ends_the_run_incomplete(fmu_dir, tmp_path, capsys):
    """lambda_theta = 1e308 overflowed the Lyapunov function to inf from the first step, and
    the run was marked complete: it now ends there, with the variable and the time, and
    keeps the rows to that step."""
    import json

    from cosim.master.results_file import read_result_csv

    scenario = _copy(tmp_path, "undisturbed", "lambda_theta = 2.951", "lambda_theta = 1e308")
    out = tmp_path / "out"
    assert main(["run", "--scenario", str(scenario), "--fmu-dir", str(fmu_dir), "--out",
                 str(out), "--no-progress", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "lyapunov_V = inf at t = 0.002 s" in err and "Traceback" not in err
    columns, status = read_result_csv(out / "undisturbed" / "results.csv")
    assert status.startswith("incomplete: lyapunov_V = inf")
    assert len(columns["time"]) == 2 and np.isinf(columns["lyapunov_V"][-1])
    metrics = json.loads((out / "undisturbed" / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["steps_recorded"] == 2


def test_a_folder_named_like_a_shipped_scenario_does_not_shadow_it(tmp_path, monkeypatch):
    """`run --scenario undisturbed --out .` makes ./undisturbed; the second such run said
    'undisturbed: file not found'. A name is the shipped file; a path to a folder that is
    no shipped name is still reported as not found."""
    from cosim.scenarios.scenario import load_scenario, resolve_scenario_path

    monkeypatch.chdir(tmp_path)
    (tmp_path / "undisturbed").mkdir()
    assert resolve_scenario_path("undisturbed") == SCENARIO_DIR / "undisturbed.toml"
    (tmp_path / "mine").mkdir()
    with pytest.raises(ConfigError, match="mine"):
        load_scenario("mine")


def test_a_plant_option_that_does_not_fit_is_blamed_not_the_system_file(fmu_dir, tmp_path,
                                                                         capsys):
    """--plant with the controller's FMU said the shipped system file was wrong."""
    plant = str(fmu_dir / "IPBSMC.fmu")
    _refused(capsys, ["run", "--scenario", "undisturbed", "--plant", plant, "--fmu-dir",
                      str(fmu_dir), "--out", str(tmp_path / "out"), "--no-progress",
                      "--no-plots"], f"error: --plant {plant}: the FMU does not fit the system")


@pytest.mark.parametrize("dask, needle", [
    (None, "no scheduler configured"),  # --dask alone, and none in the Dask configuration
    ("tcp://127.0.0.1:9", "cannot connect"),  # the discard port: nothing listens there
])
def test_a_dask_refusal_writes_nothing(tmp_path, capsys, monkeypatch, dask, needle):
    """Both refusals used to leave runs.csv and study.json in --out."""
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    out = tmp_path / "out"
    _refused(capsys, ["study", "noise_seeds", "--out", str(out), "--no-progress", "--dask",
                      *([dask] if dask else [])], needle)
    assert not out.exists()
