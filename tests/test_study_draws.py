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
