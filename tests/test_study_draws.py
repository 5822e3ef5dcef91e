"""Study files' Monte Carlo draws that scale the parts of one quantity together."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.exceptions import ConfigError


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_relative_draw_scales_the_parts_of_one_quantity_together(tmp_path):
    """``scales``: Jy_pitch takes Jy's factor in every draw, so the drawn yaw inertia keeps
    its shape (its level-flight value over its pitch-turning part is the nominal ratio); a
    scales list without a relative draw is refused with the field named."""
    from cosim.studies.file import load_study

    text = """
name = "scaled"
scenario = "undisturbed"
[monte_carlo]
count = 50
seed = 3
[monte_carlo.parameters]
"Aero2Plant.Jy" = { distribution = "uniform", relative = 0.2, scales = ["Aero2Plant.Jy_pitch"] }
"""
    loaded = load_study(write(tmp_path, text))
    assert loaded.parameter_names == ["Aero2Plant.Jy", "Aero2Plant.Jy_pitch"]
    runs = loaded.runs({"Aero2Plant.Jy": 0.0238, "Aero2Plant.Jy_pitch": 0.0219})
    jy = np.array([r["Aero2Plant.Jy"] for r in runs])
    jy_pitch = np.array([r["Aero2Plant.Jy_pitch"] for r in runs])
    assert np.allclose(jy / jy_pitch, 0.0238 / 0.0219, rtol=1e-14)
    assert jy.min() < 0.0219 < 0.0238 < jy.max() <= 0.0238 * 1.2  # Jy alone would cross Jy_pitch
    bad = text.replace('relative = 0.2, ', 'low = 0.02, high = 0.03, ')
    with pytest.raises(ConfigError, match="monte_carlo.parameters.Aero2Plant.Jy.scales"):
        load_study(write(tmp_path, bad))


@pytest.mark.parametrize("axis, needle", [
    ('"Aero2Estimator.method" = [2, 1.5]', "Aero2Estimator.method = 1.5"),
    ('"Aero2Estimator.method" = { start = 1, stop = 4, num = 3 }', "Aero2Estimator.method = 1.0"),
    ('"Aero2Plant.counts_pitch" = [2880, true]', "Aero2Plant.counts_pitch = True"),
    ('"IPBSMC.use_sign" = [0, 1]', "IPBSMC.use_sign = 0"),
    ('"IPBSMC.lambda_theta" = [true]', "IPBSMC.lambda_theta = True"),
], ids=["fraction", "range", "bool_for_int", "int_for_bool", "bool_for_real"])
def test_grid_values_take_the_model_descriptions_types(fmu_dir, tmp_path, capsys, axis, needle):
    """A grid's values have the types of the FMU's variables: a fraction, a range's real
    numbers or a Boolean for an Integer (a choice's code included), a number for a Boolean,
    a Boolean for a Real, are one line naming the study file and the run, before any run
    (they ran as round(1.5), as 1, as on, and runs.csv named values that never ran)."""
    from cosim.cli import main

    study = write(tmp_path, f'name = "typed"\nscenario = "undisturbed"\nduration = 2.0\n'
                            f'[grid]\n{axis}\n')
    out = tmp_path / "out"
    assert main(["study", str(study), "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-plots", "--no-progress", "--workers", "1"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"error: {study}: the run with") and needle in line, line
    assert not (out / "runs.csv").exists()


def test_a_monte_carlo_draw_of_an_integer_is_refused(fmu_dir, tmp_path, capsys):
    """Draws are real numbers: a Monte Carlo over an Integer (counts_pitch drew 2023.64) is
    refused before any run, saying why."""
    from cosim.cli import main

    study = write(tmp_path, 'name = "drawn"\nscenario = "undisturbed"\nduration = 2.0\n'
                            '[monte_carlo]\ncount = 3\n[monte_carlo.parameters]\n'
                            '"Aero2Plant.counts_pitch" = { distribution = "uniform", '
                            'low = 1000, high = 3000 }\n')
    assert main(["study", str(study), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"),
                 "--no-plots", "--no-progress", "--workers", "1"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "Aero2Plant.counts_pitch" in line and "Monte Carlo draws give real numbers" in line


def test_a_run_refused_for_a_grid_value_names_the_study_file(fmu_dir, tmp_path):
    """A value the FMU refuses (theta_0 beyond the stops) fails its run naming the study
    file that set it, not the scenario file (the error blamed the scenario's [plant])."""
    from cosim.cli import main
    from cosim.studies.results import read_table

    study = write(tmp_path, 'name = "blamed"\nscenario = "undisturbed"\nduration = 2.0\n'
                            '[grid]\n"Aero2Plant.theta_0" = [1.6]\n')
    out = tmp_path / "out"
    assert main(["study", str(study), "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-plots", "--no-progress", "--workers", "1"]) == 0
    table = read_table(out / "runs.csv")
    assert table["status"] == ["failed"]
    assert table["error"][0].startswith(f"{study}: field 'plant.theta_0'"), table["error"]
