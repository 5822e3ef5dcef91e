"""``python -m cosim gap``: the terms file and its refusals, the figures and the distance to the
paper's hardware figures by hand, contributions against the encoder phases' spread, and the
command end to end on a reduced budget (two terms, 5 s runs, a tiny optimiser): its files, a
term that cannot change a figure shown as no contribution, resuming, a changed plan refused."""
from __future__ import annotations

import csv
import json
import math

import pytest

from cosim.cli import main
from cosim.exceptions import ConfigError
from cosim.gap.figures import FIGURE_NAMES, Figures, contributions, figures_of, resolution
from cosim.gap.paper import Target, distance, load_targets, log_ratio
from cosim.gap.terms import load_terms, plant_values
from cosim.report.metrics import METRIC_NAMES
from fmu_src.parameters import PARAMETER_NAMES, load_parameter_set

HEAD = """
[study]
undisturbed = "undisturbed"
disturbed = "disturbed"
{study}
[optimizer]
population = 5
maxiter = 1
"""
SHORT = HEAD.format(study="duration = 5.0\nphases = 1") + """
[terms.psi_enc_offset]
range = [-0.005, 0.005]
source = "the yaw zero: nothing measured can see it"
[terms.K_sp]
factors = [1.0, 3.41]
source = "the identifications"
"""


def _terms(tmp_path, text: str, name: str = "terms.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_shipped_terms_cover_the_non_idealities_with_ranges_inside_valid_values():
    spec = load_terms()
    names = {t.name for t in spec.terms}
    assert {"Fc_pitch", "Fs_pitch", "Fs_yaw", "Fc_yaw", "deadzone_p", "deadzone_y",
            "reverse_thrust_p", "reverse_thrust_y", "delay_command", "delay_measurement",
            "theta_rest", "theta_enc_offset", "psi_enc_offset", "K_sp", "tau_rotor", "thrust",
            "counts_pitch", "counts_yaw"} == names
    assert {p for t in spec.terms for p in t.parameters} <= set(PARAMETER_NAMES)
    thrust = next(t for t in spec.terms if t.name == "thrust")
    twin = spec.undisturbed.plant_start_values()
    assert thrust.values(0.7, twin)["Kyy"] == pytest.approx(0.7 * 0.00610)
    assert all(t.source for t in spec.terms) and spec.disturbed.disturbance.enabled


@pytest.mark.parametrize("term, words", [
    ('[terms.deadzone_p]\nrange = [-0.1, 0.5]\nsource = "x"',
     r"field 'terms.deadzone_p.range': deadzone_p = -0.1 at -0.1 is not a valid value: must be >= 0"),
    ('[terms.friction]\nparameters = ["Fc_roll"]\nrange = [0, 1]\nsource = "x"',
     r"field 'terms.friction': unknown plant parameter 'Fc_roll'"),
    ('[terms.Fc_roll]\nrange = [0, 1]\nsource = "x"',
     r"field 'terms.Fc_roll': unknown plant parameter 'Fc_roll'"),
    ('[terms.K_sp]\nfactors = [2.0, 1.0]\nsource = "x"', r"field 'terms.K_sp.factors': need low < high"),
    ('[terms.K_sp]\nfactors = [1.0, 2.0]\nrange = [0.0, 0.1]\nsource = "x"',
     r"field 'terms.K_sp': give one of 'range'"),
    ('[terms.K_sp]\nfactors = [1.0, 2.0]', r"missing field 'terms.K_sp.source'"),
    ('[terms.K_sp]\nfactors = [1.0, 2.0]\nsource = "x"\nsteps = 3', r"unknown field 'terms.K_sp.steps'"),
    ('[terms.theta_rest]\nfactors = [0.5, 2.0]\nsource = "x"',
     r"field 'terms.theta_rest.factors': theta_rest is 0 in the twin"),
    # a Coulomb level above the twin's static one, with no static term to raise: no valid plant
    ('[terms.Fc_yaw]\nrange = [0.001, 0.02]\nsource = "x"',
     r"field 'terms.Fc_yaw.range': at 0.02 the plant is not valid: .*Fs_yaw"),
])
def test_a_bad_terms_file_is_one_line_naming_the_file_and_field(tmp_path, term, words):
    path = _terms(tmp_path, HEAD.format(study="") + term)
    with pytest.raises(ConfigError, match=words) as error:
        load_terms(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_the_command_refuses_a_bad_terms_file_with_exit_2(tmp_path, capsys):
    path = _terms(tmp_path, HEAD.format(study="phases = 0") + '[terms.K_sp]\nfactors = [1, 2]\nsource = "x"')
    assert main(["gap", "--terms", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "study.phases" in err and "\n" not in err


def test_static_friction_below_its_coulomb_level_is_raised_to_it_in_a_combination(tmp_path):
    spec = load_terms()
    twin = spec.undisturbed.plant_start_values()
    values = plant_values(spec, {"Fc_yaw": 0.0058, "Fs_yaw": 0.0044, "Fs_pitch": 0.0,
                                 "Fc_pitch": 3e-4, "counts_pitch": 1000.4}, twin)
    assert values["Fs_yaw"] == 0.0058 and values["Fs_pitch"] == 0.0  # 0: off, no sticking
    assert values["counts_pitch"] == 1000 and isinstance(values["counts_pitch"], int)
    assert values["tau_rotor"] == 0.165  # the twin's where the point says nothing


def _metrics(**values: float) -> dict[str, float]:
    metrics = dict.fromkeys(METRIC_NAMES, 0.01)
    metrics.update(values)
    return metrics


def test_figures_are_the_encoder_groups_and_the_true_ones():
    metrics = _metrics(**{"theta_measured.steady_state_band_4s": 0.03, "theta.steady_state_band_4s": 0.02,
                          "psi_measured.settling_time_100mrad": math.nan, "Vp.peak_abs": 9.0,
                          "Vy.peak_abs": 12.0})
    f = figures_of(metrics, duration=30.0)
    assert set(f) == set(FIGURE_NAMES)
    assert f["encoder.theta.steady_4s"] == 0.03 and f["true.theta.steady_4s"] == 0.02
    assert f["encoder.psi.settling"] == 30.0  # never settled: the run's duration
    assert f["V.peak"] == 12.0
    assert all(math.isnan(v) for v in figures_of(None, 30.0).values())


def test_the_distance_by_hand():
    """Level 0.1 met at 0.2 (ln 2), a bound of 15 V met (0) and missed at 30 V (ln 2), a
    shown-only figure ignored: sqrt((1 ln2^2 + 3 * 0) / 4) and sqrt((ln2^2 + 3 ln2^2) / 4)."""
    targets = (Target("undisturbed", "encoder.theta.steady_4s", 0.1, "level", 1.0, ""),
               Target("disturbed", "V.peak", 15.0, "at_most", 3.0, ""),
               Target("disturbed", "encoder.psi.max_error", 0.4, "level", 0.0, ""))
    figures = {"undisturbed": {"encoder.theta.steady_4s": 0.2},
               "disturbed": {"V.peak": 10.0, "encoder.psi.max_error": math.nan}}
    assert distance(targets, figures) == pytest.approx(math.log(2) / 2)
    figures["disturbed"]["V.peak"] = 30.0
    assert distance(targets, figures) == pytest.approx(math.log(2))
    figures["undisturbed"]["encoder.theta.steady_4s"] = 0.1
    assert distance(targets, figures) == pytest.approx(math.sqrt(3 / 4) * math.log(2))
    figures["undisturbed"]["encoder.theta.steady_4s"] = math.nan  # a failed run
    assert distance(targets, figures) == math.inf
    # a figure below its resolution counts as the resolution: 0 is one count, not -inf
    assert log_ratio(targets[0], 0.0, 0.002) == pytest.approx(math.log(0.02))


def test_the_shipped_hardware_figures():
    targets = {t.key: t for t in load_targets()}
    assert targets["undisturbed:V.peak"].value == 10.2
    assert targets["disturbed:encoder.theta.steady_4s"].value == 0.2
    assert targets["disturbed:encoder.psi.steady_4s"].value == 0.15
    assert targets["disturbed:V.peak"].kind == "at_most"
    assert targets["undisturbed:encoder.theta.max_error"].weight == 0.0  # the start's


def _figures(values: list[float]) -> Figures:
    return Figures.of([{**dict.fromkeys(FIGURE_NAMES, 0.01), "encoder.psi.steady": v} for v in values])


def test_a_contribution_is_a_change_beyond_the_resolution_and_the_phases_spread():
    floor = resolution((2880, 4096), 0.002, 15000)
    assert floor["encoder.psi.steady"] == pytest.approx(2 * math.pi / 4096)
    assert floor["encoder.theta.settling"] == 0.002 and floor["V.peak"] == 0.0
    twin = _figures([0.020, 0.024])
    assert contributions(_figures([0.023, 0.030]), twin, floor)["encoder.psi.steady"] is None  # overlap
    assert contributions(_figures([0.021]), _figures([0.0205]), floor)["encoder.psi.steady"] is None
    assert contributions(_figures([0.030, 0.034]), twin, floor)["encoder.psi.steady"] == pytest.approx(0.010)


@pytest.fixture(scope="module")
def gap_run(fmu_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("gap")
    terms = _terms(folder, SHORT)
    out = folder / "out"
    args = ["gap", "--terms", str(terms), "--out", str(out), "--fmu-dir", str(fmu_dir),
            "--workers", "2", "--no-progress"]
    assert main(args) == 0
    return terms, out, args


def test_gap_writes_its_files_and_every_planned_run(gap_run):
    _, out, _ = gap_run
    data = json.loads((out / "gap.json").read_text())
    # (twin + 2 terms x 2 ends + all + closest) x 2 cases x 1 phase + (1 + 1) x 5 x 2 cases
    assert data["runs"] == 7 * 2 + 2 * 5 * 2
    with (out / "runs.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == data["runs"] and {r["status"] for r in rows} == {"complete"}
    assert data["search"]["evaluations"] == 10
    text = (out / "gap.md").read_text()
    for words in ("paper, hardware", "twin", "K_sp x3.41", "closest (optimiser)",
                  "on the encoder angle", "on the true angle"):
        assert words in text
    params = load_parameter_set(out / "closest.toml")
    point = data["closest"]["point"]
    assert params.K_sp == pytest.approx(0.00744 * point.get("K_sp", 1.0))
    assert params.tau_rotor == 0.165 and params.counts_yaw == 4096  # the twin's
    assert math.isfinite(data["closest"]["distance"])


def test_a_term_that_cannot_change_a_figure_shows_as_no_contribution(gap_run):
    """The yaw encoder's zero moves the yaw reading, not the yaw (whose dynamics do not
    depend on it): the yaw error the encoder sees from 4 s is the twin's to within a count,
    while the true one is off by the offset, 5 mrad (3 counts), which moves its maximum by
    up to that. Only the error the loop starts from differs, by the offset, and its remnant at
    4 s is a fraction of it. Pitch stiffness 3.41 x moves the pitch error."""
    _, out, _ = gap_run
    data = json.loads((out / "gap.json").read_text())
    for end in ("low", "high"):
        for case in ("undisturbed", "disturbed"):
            changes = data["ends"]["psi_enc_offset"][end]["changes"][case]
            assert changes["encoder.psi.steady_4s"] is None
            assert abs(changes["true.psi.steady_4s"] or 0.0) <= 0.005 + 2 * math.pi / 4096
    assert data["ends"]["K_sp"]["high"]["changes"]["undisturbed"]["encoder.theta.steady_4s"] > 0
    assert data["ends"]["K_sp"]["low"]["changes"]["undisturbed"]["encoder.theta.steady_4s"] is None
    row = next(line for line in (out / "gap.md").read_text().splitlines()
               if line.startswith("| psi_enc_offset"))
    assert row.split("|")[2].strip().endswith("/ =")  # its steady |e| from 4 s, yaw: '='


def test_gap_resumes_without_running_again_and_refuses_another_plan(gap_run, capsys):
    terms, out, args = gap_run
    before = (out / "runs.csv").read_text()
    distance = json.loads((out / "gap.json").read_text())["closest"]["distance"]
    assert main(args + ["--resume"]) == 0
    assert (out / "runs.csv").read_text() == before
    assert json.loads((out / "gap.json").read_text())["closest"]["distance"] == distance
    capsys.readouterr()
    assert main(args) == 2  # a table there and no --resume
    assert "use another --out or --resume" in capsys.readouterr().err
    terms.write_text(SHORT.replace("maxiter = 1", "maxiter = 2"))
    try:
        assert main(args + ["--resume"]) == 2
        assert "planned other runs" in capsys.readouterr().err
    finally:
        terms.write_text(SHORT)
