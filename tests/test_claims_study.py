"""``python -m cosim claims`` end to end on a reduced budget, through the FMUs: a claims file
whose verdicts are known in kind (a mechanism that matters is supported: the shipped yaw
loop leans on its switching term; one that changes nothing is refuted; a bound that holds is
supported), the power of a weakening the study must see, the files, and resuming."""
from __future__ import annotations

import json

import pytest

from cosim.cli import main

SHORT = """
name = "short_disturbance"
parameter_set = "aero2_hifi"
controller_parameter_set = "aero2"
duration = 6.0
step = 0.002
[controller]
integral_init = "surface"
[estimator]
method = "levant"
[plant]
theta_0 = 0.1
psi_0 = 0.1
[reference.theta]
amplitude = 0.15
frequency = 0.05
phase = -1.5707963267948966
offset = 0.25
[reference.psi]
amplitude = 0.8
frequency = 0.05
phase = -1.5707963267948966
offset = 0.9
[metrics]
steady_state_from = 3.0
[disturbance]
enabled = true
std = [12.0, 12.0]
sample_time = 0.1
"""

CLAIMS = """
[[claim]]
id = "switching"
claim = "the switching term holds the errors down"
scenario = "{scenario}"
figure = "steady_error"
ablation = "gamma_zero"

[[claim]]
id = "passivity"
claim = "the passivity term improves yaw tracking"
scenario = "{scenario}"
figure = "rmse_psi"
ablation = "no_passivity"
term = "passivity"

[[claim]]
id = "bound"
claim = "steady error below 0.5 rad"
scenario = "{scenario}"
figure = "steady_error"
bound = 0.5

[[claim]]
id = "effort"
claim = "less effort than SMC"
scenario = "{scenario}"
figure = "effort"
rival = "SMC"
"""

WEAKENINGS = """
[gamma_zero]
description = "gamma = 0"
[gamma_zero.controller]
gamma_theta = 0.0
gamma_psi = 0.0

[no_passivity]
description = "no passivity term"
[no_passivity.controller]
passivity_term = false
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("claims_files")
    scenario = folder / "short.toml"
    scenario.write_text(SHORT)
    claims = folder / "claims.toml"
    claims.write_text(CLAIMS.format(scenario=scenario))
    weakenings = folder / "weakenings.toml"
    weakenings.write_text(WEAKENINGS)
    return claims, weakenings


def _args(files, fmu_dir, out, *extra):
    claims, weakenings = files
    return ["claims", "--claims", str(claims), "--weakenings", str(weakenings), "--seeds", "3",
            "--tunings", "1", "--out", str(out), "--fmu-dir", str(fmu_dir), "--no-progress",
            "--workers", "2", *extra]


@pytest.fixture(scope="module")
def study(files, fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("claims_out")
    assert main(_args(files, fmu_dir, out)) == 0
    return out


def test_claims_json_has_one_object_per_claim_with_the_issues_fields(study):
    data = json.loads((study / "claims.json").read_text())
    claims = {c["id"]: c for c in data["claims"]}
    assert list(claims) == ["switching", "passivity", "bound", "effort"]
    for c in claims.values():
        for key in ("claim", "scenario", "ablation", "effect", "ci_low", "ci_high", "unit",
                    "verdict", "reason"):
            assert key in c, key
        assert c["verdict"] in ("supported", "refuted", "not testable on the Aero 2")
        assert c["ci_low"] <= c["effect"] <= c["ci_high"]
    # a mechanism that matters, one that changes nothing the encoders see, a bound that holds
    assert claims["switching"]["verdict"] == "supported"
    assert claims["passivity"]["verdict"] == "refuted", claims["passivity"]["reason"]
    assert claims["bound"]["verdict"] == "supported"
    assert claims["effort"]["unit"] == "%" and claims["effort"]["ablation"] == "SMC (its tunings)"
    assert "of the psi torque" in claims["passivity"]["reason"]  # the excitation, in words
    md = (study / "claims.md").read_text()
    assert "steady \\|e\\|" in md and "**supported**" in md and "**refuted**" in md


def test_the_power_sees_a_missing_switching_term(study):
    power = json.loads((study / "power.json").read_text())
    rows = {r["weakening"]: r for r in power["weakenings"]}
    assert set(rows) == {"gamma_zero", "no_passivity"}
    assert rows["gamma_zero"]["default_study_bounds"]["detected"]
    assert "undisturbed: steady |e| psi" in rows["gamma_zero"]["default_study_bounds"]["failed"][0]
    undisturbed = rows["gamma_zero"]["figures"]["undisturbed"]  # one run a case: exact
    assert undisturbed["detected"] and "steady_error" in undisturbed["by"]
    assert not rows["no_passivity"]["default_study_bounds"]["detected"]
    assert not any(v["detected"] for v in rows["no_passivity"]["figures"].values())
    assert "default study: its bounds" in (study / "power.md").read_text()


def test_resume_runs_nothing_more_and_another_plan_is_refused(study, files, fmu_dir, capsys):
    before = json.loads((study / "claims.json").read_text())
    capsys.readouterr()
    assert main(_args(files, fmu_dir, study, "--resume")) == 0
    out = capsys.readouterr().out
    assert "already done" in out
    runs = int(out.split(" runs, ")[0].split()[-1])
    assert f"{runs} already done" in out
    after = json.loads((study / "claims.json").read_text())
    assert [c["verdict"] for c in after["claims"]] == [c["verdict"] for c in before["claims"]]
    assert [c["effect"] for c in after["claims"]] == [c["effect"] for c in before["claims"]]
    claims, weakenings = files
    args = _args(files, fmu_dir, study, "--resume")
    args[args.index("--seeds") + 1] = "2"
    assert main(args) == 2
    assert "planned other runs" in capsys.readouterr().err
    assert main(_args(files, fmu_dir, study)) == 2  # a table is there, and no --resume
    assert "--resume" in capsys.readouterr().err


@pytest.mark.parametrize("option, words", [(["--seeds", "1"], "--seeds 1"),
                                           (["--tunings", "4"], "--tunings 4")])
def test_bad_options_are_one_line(files, fmu_dir, tmp_path, capsys, option, words):
    args = _args(files, fmu_dir, tmp_path / "x")
    i = args.index(option[0])
    args[i + 1] = option[1]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
