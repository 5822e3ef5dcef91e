"""Scenario references in files: the plain form as it always was (bit for bit), the composite
form (sinusoids, prefiltered steps and ramps), every refusal naming its file and field, the
speed of the signal table, and the SSP export's refusal of what it cannot express."""
from __future__ import annotations

import math
import re
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import (MAX_REFERENCE_COMPONENTS, SCENARIO_DIR, load_scenario)
from cosim.ssp.export import REFERENCE_FIELDS, exportable, internal_reference_values
from fmu_src.reference import Ramp, Reference, Sinusoid, Step
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop

COMPOSITE = ("sinusoids", "steps", "ramps", "prefilter_omega")


def _plain(path: Path) -> bool:
    """A shipped scenario whose references are the plain form (one sinusoid an axis)."""
    raw = tomllib.loads(path.read_text(encoding="utf-8")).get("reference", {})
    return not any(key in table for table in raw.values() for key in COMPOSITE)


SHIPPED = [p for p in sorted(SCENARIO_DIR.glob("*.toml")) if _plain(p)]
"""The shipped scenarios of the plain form (identify_excitation's multisines are composite)."""
UNDISTURBED = SCENARIO_DIR / "undisturbed.toml"
_SECTION = re.compile(r"^\[reference\.(theta|psi)\][^\n]*\n(?:(?!\[)[^\n]*\n)*", re.MULTILINE)


def scenario_file(tmp_path: Path, theta: str | None = None, psi: str | None = None,
                  extra: str = "") -> Path:
    """A copy of the shipped undisturbed scenario with its ``[reference.theta]`` and/or
    ``[reference.psi]`` body replaced (None keeps the shipped one)."""
    bodies = {"theta": theta, "psi": psi}

    def replace(match: re.Match) -> str:
        body = bodies[match.group(1)]
        return match.group(0) if body is None else f"[reference.{match.group(1)}]\n{body.strip()}\n\n"

    text, count = _SECTION.subn(replace, UNDISTURBED.read_text(encoding="utf-8"))
    assert count == 2
    path = tmp_path / "edited.toml"
    path.write_text(extra + text, encoding="utf-8")
    return path


def _bits(array) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=float).view(np.uint64)


# --- the plain form, as it always was -------------------------------------------------------

@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_scenarios_parse_to_the_same_sinusoids(path):
    raw = tomllib.loads(path.read_text(encoding="utf-8"))["reference"]
    scenario = load_scenario(path)
    for axis, ref in (("theta", scenario.reference_theta), ("psi", scenario.reference_psi)):
        assert type(ref) is Sinusoid
        assert ref == Sinusoid(**{k: float(v) for k, v in raw.get(axis, {}).items()})


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_signals_are_the_bits_of_a_plain_sinusoid(path):
    scenario = load_scenario(path)
    raw = tomllib.loads(path.read_text(encoding="utf-8"))["reference"]
    times = (np.arange(scenario.steps) * scenario.step).tolist()
    table = scenario.signals(None)
    for first, axis in ((0, "theta"), (1, "psi")):
        plain = Sinusoid(**{k: float(v) for k, v in raw.get(axis, {}).items()})
        expected = np.array(plain.evaluate_many(times)).T
        assert np.array_equal(_bits(table[:, first:6:2]), _bits(expected))
        for k in (0, 1, min(4321, scenario.steps // 2), scenario.steps - 1):
            assert _bits(table[k, first:6:2]).tolist() == _bits(plain.evaluate(times[k])).tolist()


def test_plain_form_defaults_and_empty_tables(tmp_path):
    path = scenario_file(tmp_path, theta="amplitude = 0.1", psi="")
    scenario = load_scenario(path)
    assert scenario.reference_theta == Sinusoid(0.1, 0.0, 0.0, 0.0)
    assert scenario.reference_psi == Sinusoid()


# --- the composite form ---------------------------------------------------------------------

COMPOSITE = """
offset = 0.1
prefilter_omega = 3.0
sinusoids = [{amplitude = 0.05, frequency = 0.2, phase = 0.5}, {amplitude = 0.02, frequency = 1}]
steps = [{time = 1.0, size = 0.2}, {time = 4, size = -0.1}]
ramps = [{time = 2.0, slope = 0.01}]
"""


def test_composite_form_parses_to_a_reference(tmp_path):
    scenario = load_scenario(scenario_file(tmp_path, theta=COMPOSITE))
    assert scenario.reference_theta == Reference(
        offset=0.1, sinusoids=(Sinusoid(0.05, 0.2, 0.5), Sinusoid(0.02, 1.0, 0.0)),
        steps=(Step(1.0, 0.2), Step(4.0, -0.1)), ramps=(Ramp(2.0, 0.01),), prefilter_omega=3.0)
    assert type(scenario.reference_psi) is Sinusoid  # the shipped one, untouched


def test_plain_fields_beside_lists_are_the_first_sinusoid(tmp_path):
    body = ("amplitude = 0.2\nfrequency = 0.05\nphase = -1.0\noffset = 0.2\nprefilter_omega = 2\n"
            "steps = [{time = 5, size = 0.1}]\nsinusoids = [{amplitude = 0.01, frequency = 2}]\n")
    ref = load_scenario(scenario_file(tmp_path, psi=body)).reference_psi
    assert ref == Reference(0.2, (Sinusoid(0.2, 0.05, -1.0), Sinusoid(0.01, 2.0)),
                            (Step(5.0, 0.1),), (), 2.0)


def test_arrays_of_tables_work_too(tmp_path):
    body = ("prefilter_omega = 2.0\n\n[[reference.theta.steps]]\ntime = 1.0\nsize = 0.3\n\n"
            "[[reference.theta.ramps]]\ntime = 2.0\nslope = -0.02\n")
    ref = load_scenario(scenario_file(tmp_path, theta=body)).reference_theta
    assert ref == Reference(steps=(Step(1.0, 0.3),), ramps=(Ramp(2.0, -0.02),), prefilter_omega=2.0)


def test_composite_signals_are_the_scalar_references(tmp_path):
    scenario = load_scenario(scenario_file(tmp_path, theta=COMPOSITE, psi=COMPOSITE))
    table = scenario.signals(None)
    ref = scenario.reference_theta
    times = np.arange(scenario.steps) * scenario.step
    expected = np.array([ref.evaluate(t) for t in times.tolist()])
    assert np.array_equal(_bits(table[:, 0:6:2]), _bits(expected))
    assert np.array_equal(_bits(table[:, 1:6:2]), _bits(expected))
    assert table[-1, 0] == pytest.approx(0.1 + 0.2 - 0.1 + 0.01 * (30.0 - 0.002 - 2.0 - 2 / 3.0)
                                         + 0.05 * math.sin(2 * math.pi * 0.2 * 29.998 + 0.5)
                                         + 0.02 * math.sin(2 * math.pi * 29.998), abs=1e-12)


def test_signals_of_a_long_composite_run_are_fast(tmp_path):
    """1e5 steps, a few components per axis: well under a second (about 0.1 s here)."""
    scenario = load_scenario(scenario_file(tmp_path, theta=COMPOSITE, psi=COMPOSITE))
    scenario = scenario.with_changes(duration=200.0)
    assert scenario.steps == 100_000
    start = time.perf_counter()
    table = scenario.signals(None)
    assert time.perf_counter() - start < 1.5
    assert np.isfinite(table).all()


def test_direct_simulation_takes_a_reference(tmp_path):
    scenario = load_scenario(scenario_file(tmp_path, theta=COMPOSITE)).with_changes(duration=2.0)
    rows = simulate_closed_loop(scenario.closed_loop_case())
    expected = [scenario.reference_theta.evaluate(t)[0] for t in rows["time"].tolist()]
    assert rows["theta_ref"].tolist() == expected
    case = ClosedLoopCase(reference_theta=Reference(steps=(Step(0.1, 0.2),), prefilter_omega=5.0),
                          duration=0.5)
    assert simulate_closed_loop(case)["theta_ref"][-1] > 0.0


# --- refusals: one line naming the file and the field ---------------------------------------

REFUSED = {
    "step-without-prefilter": ("steps = [{time = 1, size = 0.1}]", "reference.theta.prefilter_omega"),
    "ramp-without-prefilter": ("ramps = [{time = 1, slope = 0.1}]", "reference.theta.prefilter_omega"),
    "prefilter-zero": ("prefilter_omega = 0\nsteps = [{time = 1, size = 0.1}]",
                       "reference.theta.prefilter_omega"),
    "prefilter-negative": ("prefilter_omega = -2.0\nsteps = [{time = 1, size = 0.1}]",
                           "reference.theta.prefilter_omega"),
    "prefilter-inf": ("prefilter_omega = inf\nsteps = [{time = 1, size = 0.1}]",
                      "reference.theta.prefilter_omega"),
    "prefilter-nan": ("prefilter_omega = nan\nramps = [{time = 1, slope = 0.1}]",
                      "reference.theta.prefilter_omega"),
    "prefilter-above-nyquist": ("prefilter_omega = 1571.0\nsteps = [{time = 1, size = 0.1}]",
                                "reference.theta.prefilter_omega"),
    "prefilter-not-a-number": ("prefilter_omega = 'fast'", "reference.theta.prefilter_omega"),
    "frequency-negative": ("amplitude = 0.1\nfrequency = -0.5", "reference.theta.frequency"),
    "frequency-nan": ("amplitude = 0.1\nfrequency = nan", "reference.theta.frequency"),
    "frequency-inf": ("amplitude = 0.1\nfrequency = inf", "reference.theta.frequency"),
    "frequency-1e308": ("amplitude = 0.1\nfrequency = 1e308", "reference.theta.frequency"),
    "frequency-above-nyquist": ("amplitude = 0.1\nfrequency = 250.001", "reference.theta.frequency"),
    "listed-frequency-above-nyquist": ("sinusoids = [{amplitude = 0.1, frequency = 1e308}]",
                                       "reference.theta.sinusoids[0].frequency"),
    "listed-frequency-negative": (
        "sinusoids = [{amplitude = 0.1, frequency = 1}, {amplitude = 0.1, frequency = -1}]",
        "reference.theta.sinusoids[1].frequency"),
    "amplitude-inf": ("amplitude = inf", "reference.theta.amplitude"),
    "offset-nan": ("offset = nan", "reference.theta.offset"),
    "phase-inf": ("amplitude = 0.1\nphase = -inf", "reference.theta.phase"),
    "listed-amplitude-nan": ("sinusoids = [{amplitude = nan, frequency = 1}]",
                             "reference.theta.sinusoids[0].amplitude"),
    "listed-phase-inf": ("sinusoids = [{amplitude = 0.1, frequency = 1, phase = inf}]",
                         "reference.theta.sinusoids[0].phase"),
    "step-time-nan": ("prefilter_omega = 2\nsteps = [{time = nan, size = 0.1}]",
                      "reference.theta.steps[0].time"),
    "step-size-inf": ("prefilter_omega = 2\nsteps = [{time = 1, size = 0.1}, {time = 2, size = inf}]",
                      "reference.theta.steps[1].size"),
    "ramp-time-inf": ("prefilter_omega = 2\nramps = [{time = inf, slope = 0.1}]",
                      "reference.theta.ramps[0].time"),
    "ramp-slope-nan": ("prefilter_omega = 2\nramps = [{time = 1, slope = -nan}]",
                       "reference.theta.ramps[0].slope"),
    "offset-inf-composite": ("offset = inf\nsinusoids = []", "reference.theta.offset"),
    "too-many-steps": ("prefilter_omega = 2\nsteps = ["
                       + ", ".join(f"{{time = {i}, size = 0.001}}" for i in range(101)) + "]",
                       "reference.theta"),
    "too-many-together": ("amplitude = 0.1\nprefilter_omega = 2\nsinusoids = ["
                          + ", ".join("{amplitude = 0.001, frequency = 1}" for _ in range(50))
                          + "]\nramps = ["
                          + ", ".join(f"{{time = {i}, slope = 0.001}}" for i in range(50)) + "]",
                          "reference.theta"),
    "unknown-key-in-step": ("prefilter_omega = 2\nsteps = [{time = 1, size = 0.1, sise = 2}]",
                            "reference.theta.steps[0].sise"),
    "unknown-key-in-sinusoid": ("sinusoids = [{amplitude = 0.1, frequency = 1, offset = 1}]",
                                "reference.theta.sinusoids[0].offset"),
    "unknown-key-in-axis": ("prefilter_omega = 2\nstep = [{time = 1, size = 0.1}]",
                            "reference.theta.step"),
    "wrong-type-size": ("prefilter_omega = 2\nsteps = [{time = 1, size = 'big'}]",
                        "reference.theta.steps[0].size"),
    "wrong-type-list": ("prefilter_omega = 2\nsteps = 3", "reference.theta.steps"),
    "item-not-a-table": ("prefilter_omega = 2\nramps = [1.0]", "reference.theta.ramps[0]"),
    "missing-size": ("prefilter_omega = 2\nsteps = [{time = 1}]", "reference.theta.steps[0].size"),
    "missing-frequency": ("sinusoids = [{amplitude = 0.1}]", "reference.theta.sinusoids[0].frequency"),
    "bool-is-not-a-time": ("prefilter_omega = 2\nsteps = [{time = true, size = 1}]",
                           "reference.theta.steps[0].time"),
}


@pytest.mark.parametrize("body, field", REFUSED.values(), ids=REFUSED.keys())
def test_refusals_name_the_file_and_the_field(tmp_path, body, field):
    path = scenario_file(tmp_path, theta=body)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert f"'{field}'" in message


def test_refusals_on_the_yaw_axis_name_it(tmp_path):
    path = scenario_file(tmp_path, psi="ramps = [{time = 1, slope = 0.1}]")
    with pytest.raises(ConfigError, match=re.escape("'reference.psi.prefilter_omega'")):
        load_scenario(path)


def test_limits_are_inclusive(tmp_path):
    """Exactly 1/(2 step) Hz, exactly pi/step rad/s and exactly the most components pass."""
    body = ("amplitude = 0.1\nfrequency = 250.0\nprefilter_omega = " + repr(math.pi / 0.002)
            + "\nsteps = [" + ", ".join(f"{{time = {i}, size = 0.001}}"
                                        for i in range(MAX_REFERENCE_COMPONENTS - 1)) + "]")
    ref = load_scenario(scenario_file(tmp_path, theta=body)).reference_theta
    assert len(ref.sinusoids) + len(ref.steps) == MAX_REFERENCE_COMPONENTS
    assert ref.sinusoids[0].frequency == 250.0 and ref.prefilter_omega == math.pi / 0.002


def test_nyquist_follows_the_scenario_step(tmp_path):
    path = scenario_file(tmp_path, theta="amplitude = 0.1\nfrequency = 30.0")
    text = path.read_text(encoding="utf-8").replace("step = 0.002", "step = 0.02")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape("'reference.theta.frequency'") + ".*25.0 Hz"):
        load_scenario(path)


# --- the SSP export: one sinusoid plus an offset only ---------------------------------------

def test_exportable_refuses_a_stepped_reference(tmp_path):
    path = scenario_file(tmp_path, theta="prefilter_omega = 2\nsteps = [{time = 1, size = 0.1}]")
    with pytest.raises(ConfigError) as info:
        exportable(load_scenario(path))
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    assert "'reference.theta.steps'" in message
    with pytest.raises(ConfigError, match=re.escape("'reference.theta.steps'")):
        internal_reference_values(load_scenario(path))


@pytest.mark.parametrize("body, field", [
    ("prefilter_omega = 2\nramps = [{time = 1, slope = 0.1}]", "reference.psi.ramps"),
    ("amplitude = 0.1\nfrequency = 0.1\nsinusoids = [{amplitude = 0.1, frequency = 1}]",
     "reference.psi.sinusoids"),
    ("sinusoids = [{amplitude = 0.1, frequency = 1}, {amplitude = 0.1, frequency = 2}]",
     "reference.psi.sinusoids"),
])
def test_exportable_refuses_ramps_and_sums(tmp_path, body, field):
    scenario = load_scenario(scenario_file(tmp_path, psi=body))
    with pytest.raises(ConfigError, match=re.escape(f"'{field}'")):
        exportable(scenario)


def test_exportable_refuses_a_reference_set_in_code():
    scenario = load_scenario("undisturbed").with_changes(
        source=None, reference_theta=Reference(steps=(Step(1.0, 0.1),), prefilter_omega=1.0))
    with pytest.raises(ConfigError, match=r"scenario 'undisturbed': field 'reference\.theta\.steps'"):
        exportable(scenario)


def test_internal_reference_of_plain_and_single_sinusoid_forms(tmp_path):
    shipped = load_scenario("undisturbed")
    exportable(shipped)
    values = internal_reference_values(shipped)
    assert values["internal_reference"] is True
    for axis, ref in (("theta", shipped.reference_theta), ("psi", shipped.reference_psi)):
        for name in REFERENCE_FIELDS:
            assert values[f"{axis}_ref_{name}"] == getattr(ref, name)
    # one listed sinusoid plus an offset (a prefilter with nothing to filter) is expressible
    single = load_scenario(scenario_file(
        tmp_path, theta="offset = 0.3\nprefilter_omega = 2\n"
                        "sinusoids = [{amplitude = 0.1, frequency = 0.2, phase = 1.0}]"))
    exportable(single)
    values = internal_reference_values(single)
    assert [values[f"theta_ref_{n}"] for n in REFERENCE_FIELDS] == [0.1, 0.2, 1.0, 0.3]
    times = (np.arange(2000) * 0.002).tolist()
    internal = Sinusoid(*(values[f"theta_ref_{n}"] for n in REFERENCE_FIELDS))
    assert single.reference_theta.evaluate_many(times) == internal.evaluate_many(times)
