"""``python -m cosim identify``: the plant's parameters fitted to a log.

The emulator (a separate process, on 127.0.0.1) runs a plant whose parameters the identifier
is not told, IPBSMC drives it through the HIL slave on 12 s of the shipped excitation, and
the emulator writes its own log (``--log``: what its model was driven by and measured, on
its clock, so the machine's load changes the run but not the log's truth). That log, with
the hardware's encoders, is identified back within :data:`TOLERANCE` (the delay with the
rotor lag within :data:`LAG_TOLERANCE`: 12 s pins their sum); so is the same log with white
noise of one count on the angles. Refusals in one line, each naming what is missing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.hil.process import EmulatorProcess
from cosim.logs.format import read_log, write_log
from cosim.logs.free import FREE, START_SET
from cosim.logs.identify import check_log, parse_names
from cosim.scenarios.scenario import SCENARIO_DIR
from cosim.exceptions import ConfigError
from fmu_src.device.backend import PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV
from fmu_src.parameters import load_parameter_set

from fmu_helpers import trust

HIDDEN = {"K_sp": 0.0112, "Kpp": 0.0035, "Kpy": 0.0012, "Kyp": -0.0035, "Kyy": 0.0055,
          "Dp": 0.0024, "Dy": 0.0025, "Fc_yaw": 0.0035, "Fs_yaw": 0.0075, "tau_rotor": 0.19,
          "delay_command": 0.008}
"""The emulated unit: aero2_hifi with every parameter the identifier fits by default moved
beyond its tolerance from where the fit starts (the aero2 set, or a typical size where
aero2 has the effect off): K_sp x1.5, the four thrust gains by 9-12 %, the dampings by
+20 / +30 %, the yaw friction +17 % (sliding, from the start's 0.003) and -17 % (static,
from 0.009), a slower rotor (0.19 s against 0.165) and four samples of delay (8 ms against
the start's 4)."""
TOLERANCE = {"K_sp": 0.03, "Kpp": 0.03, "Kpy": 0.05, "Kyp": 0.03, "Kyy": 0.03, "Dp": 0.15,
             "Dy": 0.10, "Fc_yaw": 0.05, "Fs_yaw": 0.05, "tau_rotor": 0.05}
"""Relative error allowed on each default parameter but the delay. Measured on this log in
docs/twin.md, with and without a count of noise on the angles."""
LAG_TOLERANCE = 0.03
"""Relative error allowed on the delay plus the rotor lag (s). 12 s of the excitation pins
that sum, not its split: two logs gave delays of 5.7 and 15.5 ms against the true 8 (standard
errors 2.5 and 3.5 ms, correlation with the lag -0.84), and sums of 0.1986 and 0.1997 s
against 0.198."""
WATCHDOG = 0.5
"""s, the emulator's and the slave's: as the fault tests' relaxed one, so that a starved
scheduler on a loaded machine (the emulator unscheduled for 0.1 s) does not stop the run
that makes the log."""
NOISY_FACTOR = 2.0
"""The tolerances widen by this with one count of white noise on the angles."""


def truth() -> dict[str, float]:
    return load_parameter_set("aero2_hifi").with_values(**HIDDEN).as_dict()


def test_every_fitted_parameter_starts_beyond_its_tolerance():
    """So that a fit that moved nothing fails the recovery."""
    true, start = truth(), load_parameter_set(START_SET).as_dict()
    for name, tolerance in TOLERANCE.items():
        begin = start[name] or FREE[name].typical
        error = abs(begin / true[name] - 1.0)
        assert error > tolerance, (name, begin, true[name])
    lag = start["delay_command"] or FREE["delay_command"].typical
    begin = lag + start["tau_rotor"]
    assert abs(begin / (true["delay_command"] + true["tau_rotor"]) - 1.0) > LAG_TOLERANCE


@pytest.fixture(scope="module")
def emulator_log(fmu_dir, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("identify")
    preset = folder / "unit.toml"
    text = "\n".join(f"{name} = {value!r}" for name, value in truth().items())
    preset.write_text(f'description = "a unit the identifier is not told of"\n{text}\n')
    scenario = folder / "excitation.toml"
    shipped = (SCENARIO_DIR / "identify_excitation.toml").read_text()
    assert "duration = 60.0" in shipped
    scenario.write_text(shipped.replace("duration = 60.0", "duration = 12.0"))
    log = folder / "unit.csv"
    with pytest.MonkeyPatch.context() as monkeypatch, \
            EmulatorProcess(str(preset), WATCHDOG, ("--log", str(log))) as emulator:
        trust(monkeypatch, emulator)
        assert main(["run", "--scenario", str(scenario), "--plant", "hil", "--fmu-dir",
                     str(fmu_dir), "--out", str(folder / "run"), "--no-progress", "--no-plots",
                     "--hil-watchdog", str(WATCHDOG), "--hil-address", emulator.address]) == 0
    return log


def identified(log: Path, out: Path, *extra: str) -> dict:
    assert main(["identify", str(log), "--out", str(out), *extra]) == 0
    return json.loads((out / "identify.json").read_text())


def assert_recovered(report: dict, widen: float = 1.0) -> None:
    true = truth()
    for name, tolerance in TOLERANCE.items():
        if name not in report["parameters"]:
            continue
        value = report["parameters"][name]["value"]
        assert abs(value / true[name] - 1.0) <= widen * tolerance, (name, value, true[name])
    fitted = report["parameters"]
    if "delay_command" in fitted:
        lag = fitted["delay_command"]["value"] + fitted["tau_rotor"]["value"]
        true_lag = true["delay_command"] + true["tau_rotor"]
        assert abs(lag / true_lag - 1.0) <= widen * LAG_TOLERANCE, (lag, true_lag)


def test_the_emulators_log_is_identified_back(emulator_log, tmp_path, capsys):
    log = read_log(emulator_log)
    assert log.duration > 11.0  # the emulator's own, on its clock
    assert any("python -m cosim emulator" in line for line in log.comments)
    report = identified(emulator_log, tmp_path / "id")
    assert_recovered(report)
    # At the true parameters only the encoders' rounding is left: 1/sqrt(12) of a count.
    for axis in ("theta", "psi"):
        assert 0.2 < report["residual_rms_counts"][axis] < 0.5, report["residual_rms_counts"]
    fs = report["parameters"]["Fs_yaw"]  # static friction is fitted above the Coulomb level
    assert fs["bounds"][0] == pytest.approx(report["parameters"]["Fc_yaw"]["value"])
    out = capsys.readouterr().out
    assert "std error" in out and "identified.toml" in out
    # The result is a parameter set every command takes.
    params = load_parameter_set(str(tmp_path / "id" / "identified.toml"))
    assert params.K_sp == pytest.approx(report["parameters"]["K_sp"]["value"])
    assert params.counts_yaw == YAW_COUNTS_PER_REV


def test_noise_on_the_angles_is_identified_through(emulator_log, tmp_path):
    """With a count of noise, 12 s cannot always pin the delay (its standard error can be
    above its 4 ms, and identify then refuses it): the rest is fitted with it left out,
    at aero2's 0 s, which the rotor lag partly takes up."""
    log = read_log(emulator_log)
    rng = np.random.default_rng(3)
    count = 2 * np.pi / np.array([PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV])
    columns = dict(log.columns)
    for axis, size in zip(("theta", "psi"), count):
        columns[axis] = log[axis] + rng.normal(0.0, size, len(log.t))
    noisy = write_log(tmp_path / "noisy.csv", columns)
    names = list(TOLERANCE)
    report = identified(noisy, tmp_path / "id", "--params", ",".join(names))
    assert set(report["parameters"]) == set(names)
    assert_recovered(report, NOISY_FACTOR)
    for axis in ("theta", "psi"):  # rounding and a count of noise: sqrt(1/12 + 1) = 1.04
        assert 0.9 < report["residual_rms_counts"][axis] < 1.5, report["residual_rms_counts"]


def synthetic_log(tmp_path: Path, seconds: float, psi_moves: bool = True) -> Path:
    t = np.arange(0.0, seconds, 0.002)
    wave = np.sin(2 * np.pi * 0.2 * t)
    return write_log(tmp_path / "log.csv", {
        "t": t, "Vp": 3 * wave, "Vy": 3 * np.cos(2 * np.pi * 0.3 * t),
        "theta": 0.2 * wave, "psi": 0.5 * wave if psi_moves else np.zeros_like(t)})


def test_a_short_log_is_refused(tmp_path, capsys):
    assert main(["identify", str(synthetic_log(tmp_path, 6.0))]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "too short" in err and "log.csv" in err


def test_a_log_without_yaw_motion_names_the_axis(tmp_path):
    log = read_log(synthetic_log(tmp_path, 12.0, psi_moves=False))
    with pytest.raises(ConfigError, match="no excitation on the yaw axis.*Kyp, Kyy, Dy"):
        check_log(log, parse_names(None))
    check_log(log, parse_names("K_sp,Kpp,Dp"))  # what the pitch alone identifies is asked


def test_a_parameter_the_log_cannot_pin_is_refused(tmp_path, capsys):
    """The front motor never near 0 V: nothing tells its dead zone from a thrust offset."""
    t = np.arange(0.0, 12.0, 0.002)
    wave = np.sin(2 * np.pi * 0.2 * t)
    log = write_log(tmp_path / "log.csv", {"t": t, "Vp": 8 + 3 * wave, "Vy": 3 * wave,
                                           "theta": 0.2 * wave, "psi": 0.5 * wave})
    assert main(["identify", str(log), "--params", "deadzone_p,K_sp", "--max-iterations", "1",
                 "--out", str(tmp_path / "id")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot pin deadzone_p" in err
    assert not (tmp_path / "id" / "identified.toml").exists()


@pytest.mark.parametrize("text, message", [
    ("K_sp,Jz", "unknown 'Jz'"), ("K_sp,K_sp", "named twice"), (" , ", "empty")])
def test_bad_params_in_one_line(tmp_path, capsys, text, message):
    assert main(["identify", str(synthetic_log(tmp_path, 12.0)), "--params", text]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "--params" in err
