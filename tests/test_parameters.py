"""Parameter sets: the shipped files, the defaults, and the errors a bad file gives."""
from __future__ import annotations

import math

import pytest

from fmu_slave.plant_interface import PARAMETER_DOC
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import (PARAMETER_NAMES, PlantParameters, available_sets,
                                load_parameter_set, parameters_from_mapping)


def test_shipped_sets_are_listed():
    """The three documented sets ship with the package."""
    assert {"paper", "aero2", "aero2_hifi"} <= set(available_sets())


def test_paper_set_is_table_1(paper):
    """``paper`` is Table 1 as printed, with D_t = 1, no stiffness and no voltage limit."""
    assert (paper.Jp, paper.Jy, paper.Dp, paper.Dy) == (0.0232, 0.0238, 0.0020, 0.0019)
    assert (paper.Kpp, paper.Kpy, paper.Kyp, paper.Kyy) == (0.0032, 0.0014, -0.0032, 0.0061)
    assert (paper.m_h, paper.l_cm, paper.g) == (4.7, 0.1674, 9.81)
    assert paper.K_sp == 0.0 and paper.D_t == 1.0
    assert math.isinf(paper.V_max)
    assert paper.tau_rotor == 0.0 and paper.Fc_yaw == 0.0
    assert paper.counts_pitch == 0 and paper.counts_yaw == 0


def test_aero2_set_is_the_default(aero2):
    """``aero2`` equals ``PlantParameters()``: the FMU defaults are the real Aero 2."""
    assert aero2 == PlantParameters()
    assert aero2.m_h == 0.0 and aero2.l_cm == 0.0
    assert aero2.K_sp == 0.00744 and aero2.D_t == 0.16743 and aero2.V_max == 24.0
    # The notes' consistency check: steady pitch per volt D_t*Kpp/K_sp = 0.072 rad/V.
    assert aero2.D_t * aero2.Kpp / aero2.K_sp == pytest.approx(0.0722, abs=5e-4)


def test_aero2_hifi_adds_lag_friction_and_encoders(aero2, aero2_hifi):
    """``aero2_hifi`` is ``aero2`` plus rotor lag, yaw friction with its static level,
    encoder counts and rate channels derived from them."""
    assert aero2_hifi.tau_rotor == 0.165
    assert (aero2_hifi.Fc_yaw, aero2_hifi.Fs_yaw) == (0.0029, 0.0088)
    assert (aero2_hifi.counts_pitch, aero2_hifi.counts_yaw) == (2880, 4096)
    assert aero2_hifi.rate_window == 0.01
    extras = {"tau_rotor", "Fc_yaw", "Fs_yaw", "counts_pitch", "counts_yaw", "rate_window"}
    for name in set(PARAMETER_NAMES) - extras:
        assert getattr(aero2_hifi, name) == getattr(aero2, name), name


def test_set_by_path_equals_set_by_name(tmp_path):
    """A copied set loads from its path with the same values; missing keys take defaults."""
    path = tmp_path / "mine.toml"
    path.write_text('description = "two values only"\nJp = 0.03\ncounts_yaw = 1024\n')
    params = load_parameter_set(path)
    assert params == PlantParameters(Jp=0.03, counts_yaw=1024)


def _write(tmp_path, text):
    path = tmp_path / "bad_set.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, key", [
    ("Jp = 0.02\nJz = 0.01\n", "Jz"),                     # unknown key
    ('Jp = "heavy"\n', "Jp"),                             # wrong type: string
    ("K_sp = true\n", "K_sp"),                            # wrong type: bool is not a number
    ("counts_pitch = 2880.0\n", "counts_pitch"),          # wrong type: float for an integer
    ("Jp = 0.0\n", "Jp"),                                 # invalid: inertia must be > 0
    ("Dy = -0.001\n", "Dy"),                              # invalid: damping must be >= 0
    ("V_max = nan\n", "V_max"),                           # invalid: NaN limit
    ("Kpy = inf\n", "Kpy"),                               # invalid: gains must be finite
    ("counts_yaw = -1\n", "counts_yaw"),                  # invalid: negative counts
])
def test_bad_file_names_file_and_key(tmp_path, text, key):
    """Unknown key, wrong type or invalid value raise ParameterError naming file and key."""
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        load_parameter_set(path)
    message = str(info.value)
    assert str(path) in message
    assert key in message


def test_invalid_toml_names_file(tmp_path):
    """A file that is not TOML gives ParameterError naming the file."""
    path = _write(tmp_path, "Jp = = 1\n")
    with pytest.raises(ParameterError, match="bad_set.toml"):
        load_parameter_set(path)


def test_unknown_set_name_and_missing_file(tmp_path):
    """An unknown set name lists the shipped sets; a missing .toml path is named."""
    with pytest.raises(ParameterError, match="aero2"):
        load_parameter_set("no_such_set")
    missing = tmp_path / "missing.toml"
    with pytest.raises(ParameterError, match="missing.toml"):
        load_parameter_set(missing)


def test_parameter_error_is_a_value_error():
    """Callers may catch ParameterError as ValueError."""
    with pytest.raises(ValueError):
        parameters_from_mapping({"Jy": -1.0})


def test_with_values_validates():
    """``with_values`` rejects unknown names and invalid values, and keeps the others."""
    base = PlantParameters()
    assert base.with_values(V_max=12.0).V_max == 12.0
    assert base.with_values(V_max=12.0).Jp == base.Jp
    with pytest.raises(ParameterError, match="Jq"):
        base.with_values(Jq=1.0)
    with pytest.raises(ParameterError, match="g"):
        base.with_values(g=0.0)


def test_thrust_determinant():
    """det(Lambda) = Kpp*Kyy - Kpy*Kyp, positive for both shipped sets."""
    paper = load_parameter_set("paper")
    assert paper.thrust_determinant == pytest.approx(0.0032 * 0.0061 - 0.0014 * (-0.0032))
    assert paper.thrust_determinant > 0 and PlantParameters().thrust_determinant > 0


def test_parameter_doc_matches_parameter_names():
    """The plant FMU documents exactly the fields of PlantParameters."""
    assert set(PARAMETER_DOC) == set(PARAMETER_NAMES)
    assert len(PARAMETER_DOC) == len(PARAMETER_NAMES)


def test_jy_pitch_must_keep_the_yaw_inertia_positive_at_every_pitch(tmp_path):
    """Jy_pitch < 0 is refused like any inertia; so is Jy_pitch >= Jy (at theta = 90 deg the
    yaw inertia Jy - Jy_pitch would not be positive); from a file the line names the file."""
    with pytest.raises(ParameterError, match="Jy_pitch = -0.001 is invalid: must be >= 0"):
        PlantParameters(Jy_pitch=-0.001)
    with pytest.raises(ParameterError, match="Jy_pitch = 0.0238 is invalid: must be below Jy"):
        PlantParameters(Jy_pitch=0.0238)
    assert PlantParameters(Jy_pitch=0.0237).Jy_pitch == 0.0237
    bad = tmp_path / "bad_inertia.toml"
    bad.write_text("Jy = 0.02\nJy_pitch = 0.0219\n")
    with pytest.raises(ParameterError, match=r"bad_inertia.toml: .*Jy_pitch = 0.0219 .* below Jy = 0.02"):
        load_parameter_set(bad)
