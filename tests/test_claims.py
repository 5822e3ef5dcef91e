"""The claims study's parts on data with known answers: the weakenings and the claims files
(and their refusals), the figures by hand, how a claim's effect pairs its runs (an ablation's
tuning k with the law's tuning k, a rival's every tuning with every one, a bound, plant draws
as degradations), the verdicts and their reasons, the power's scenarios and bounds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.claims.figures import FIGURES, RATIO_FLOOR, coarser_count, shown, transform
from cosim.claims.plan import ArmKey
from cosim.claims.power import BASE_FIGURES, power_scenarios
from cosim.claims.spec import load_claims
from cosim.claims.verdicts import VERDICTS, claim_effect
from cosim.claims.weakenings import Change, load_weakenings
from cosim.exceptions import ConfigError
from cosim.report.checks import DEFAULT_BOUNDS, failed_checks, margin_failures
from cosim.scenarios.scenario import load_scenario
from cosim.stats.inference import decide

SHIPPED_WEAKENINGS = ("gamma_zero", "no_passivity", "inertia_half", "inertia_double",
                      "no_stiffness", "no_integral", "delay_10ms", "delay_50ms", "coarse_encoders")


def test_the_shipped_weakenings_are_the_issues_catalogue_and_apply_by_hand():
    weakenings = load_weakenings()
    assert tuple(weakenings) == SHIPPED_WEAKENINGS
    scenario = load_scenario("disturbed")
    half = weakenings["inertia_half"].apply(scenario)
    model = scenario.controller_model()
    assert half.controller_values["Jp"] == pytest.approx(0.5 * model.Jp)
    assert half.controller_values["Jy_pitch"] == pytest.approx(0.5 * model.Jy_pitch)
    assert half.controller_values["lambda_theta"] == scenario.controller_values["lambda_theta"]
    slow = weakenings["delay_50ms"].apply(weakenings["delay_10ms"].apply(scenario))
    assert slow.plant_values["delay_command"] == pytest.approx(0.06)  # 'add' stacks
    coarse = weakenings["coarse_encoders"].apply(scenario)
    assert coarse.plant_values["counts_pitch"] == 720 and coarse.plant_values["counts_yaw"] == 1024
    assert weakenings["gamma_zero"].apply(scenario).controller_values["gamma_psi"] == 0.0


@pytest.mark.parametrize("text, words", [
    ("[a]\ndescription = 1\n", "a.description"),
    ("[a.controller]\nJp = { times = 2 }\n", "a.controller.Jp"),
    ("[a.controller]\nJp = [1, 2]\n", "a.controller.Jp"),
    ("[a.plant]\ndelay_command = { add = inf }\n", "delay_command.add"),
    ("a = 1\n", "'a' must be a table"),
    ("[a]\nwhat = 1\n", "unknown field 'a.what'"),
    ("", "no weakening"),
])
def test_a_bad_weakenings_file_is_one_line_naming_the_field(tmp_path, text, words):
    path = tmp_path / "w.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=words) as error:
        load_weakenings(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_a_relative_change_of_a_value_that_is_not_a_number_is_refused():
    change = Change("x", controller={"integral_init": ("factor", 2.0)})
    with pytest.raises(ConfigError, match="integral_init"):
        change.apply(load_scenario("disturbed"))


def test_the_shipped_claims_cover_the_issues_list():
    claims = {c.id: c for c in load_claims()}
    for wanted in ("no_reaching_phase", "switching_rejects_disturbance", "passivity_tracking",
                   "passivity_effort", "passivity_chattering", "smooth_switching_chattering",
                   "robust_to_model_uncertainty", "needs_accurate_inertia_low",
                   "settling_about_2s", "lower_effort_than_smc"):
        assert wanted in claims
    assert claims["lower_effort_than_smc"].kind == "rival"
    assert claims["settling_about_2s"].kind == "bound"
    assert claims["passivity_tracking"].ablation.name == "no_passivity"
    assert claims["no_reaching_phase"].ablation.controller == {"integral_init": "zero"}
    assert claims["no_reaching_phase"].settings == {"phi": 0.05}
    assert claims["robust_to_model_uncertainty"].draws == "robustness_mc"


BASE_CLAIM = 'id = "c"\nclaim = "x"\nscenario = "disturbed"\nfigure = "rmse"\n'


@pytest.mark.parametrize("extra, words", [
    ('ablation = "gamma_zero"\nbound = 0.1\n', "exactly one of"),
    ("", "exactly one of"),
    ('ablation = "no_such"\n', "not a weakening"),
    ('rival = "LQG"\n', "rival 'LQG'"),
    ('bound = 0.1\ndraws = "robustness_mc"\n', "not with a bound"),
    ('bound = 0.1\nterm = "gravity"\n', "term 'gravity'"),
    ('bound = 0.1\nfloor = -1.0\n', "'floor'"),
    ('bound = 0.1\nextra = 1\n', "unknown field 'claim\\[0\\].extra'"),
])
def test_a_bad_claims_file_is_one_line_naming_the_claim(tmp_path, extra, words):
    path = tmp_path / "claims.toml"
    path.write_text("[[claim]]\n" + BASE_CLAIM + extra)
    with pytest.raises(ConfigError, match=words) as error:
        load_claims(path)
    assert str(path) in str(error.value)


def test_unknown_figure_scenario_and_duplicate_ids_are_refused(tmp_path):
    path = tmp_path / "claims.toml"
    path.write_text("[[claim]]\n" + BASE_CLAIM.replace('"rmse"', '"speed"') + "bound = 1.0\n")
    with pytest.raises(ConfigError, match="unknown figure 'speed'"):
        load_claims(path)
    path.write_text("[[claim]]\n" + BASE_CLAIM.replace('"disturbed"', '"nowhere"') + "bound = 1.0\n")
    with pytest.raises(ConfigError, match="nowhere"):
        load_claims(path)
    path.write_text(("[[claim]]\n" + BASE_CLAIM + "bound = 1.0\n") * 2)
    with pytest.raises(ConfigError, match="used twice"):
        load_claims(path)


METRICS = {"theta.steady_state_band": 0.02, "psi.steady_state_band": 0.03, "theta.rmse": 0.03,
           "psi.rmse": 0.04, "Vp.effort": 100.0, "Vy.effort": 300.0,
           "Vp.power_above_10hz": 1.0, "Vy.power_above_10hz": 2.0,
           "theta.boundary_layer_fraction": 0.9, "psi.boundary_layer_fraction": 0.6,
           "theta.settling_time": 1.2, "psi.settling_time": 0.7,
           "theta.oscillation_amplitude": 0.001, "psi.oscillation_amplitude": 0.004}


def test_figures_by_hand():
    scenario = load_scenario("claims_reaching")  # 2 s
    value = {name: fig.value(METRICS, scenario) for name, fig in FIGURES.items()}
    assert value["steady_error"] == 0.03 and value["steady_error_psi"] == 0.03
    assert value["rmse"] == pytest.approx(math.sqrt((0.03**2 + 0.04**2) / 2))
    assert value["effort"] == 400.0 and value["chattering"] == 3.0
    assert value["outside_layer"] == pytest.approx((0.1 + 0.4) * 2.0)
    assert value["settling"] == 1.2 and value["oscillation"] == 0.004
    assert coarser_count(scenario) == pytest.approx(2 * math.pi / 2880)
    assert FIGURES["rmse_psi"].floor(scenario) == pytest.approx(2 * math.pi / 4096)
    assert FIGURES["effort"].floor(scenario) == RATIO_FLOOR == pytest.approx(math.log(1.05))
    assert transform(FIGURES["effort"], math.e) == pytest.approx(1.0)
    assert shown(FIGURES["effort"], math.log(1.2)) == pytest.approx(20.0)
    assert math.isnan(transform(FIGURES["effort"], 0.0))


def _keys(role: str, tunings=(1, 2, 3)) -> list[ArmKey]:
    return [ArmKey("disturbed", role, tuning=t) for t in tunings]


def _effect(claim, data: dict[ArmKey, np.ndarray], arms):
    return claim_effect(claim, arms, lambda key: data[key], load_scenario(claim.scenario))


def test_an_ablation_pairs_tuning_k_with_tuning_k_and_run_k_with_run_k():
    [claim] = [c for c in load_claims() if c.id == "switching_rejects_disturbance"]
    claimed, other = _keys("IPBSMC"), _keys("ablation")
    rng = np.random.default_rng(1)
    base = [rng.normal(0.03, 0.005, 10) for _ in claimed]  # the seeds' spread is shared...
    data = {**dict(zip(claimed, base)),
            **{k: b + 0.004 + rng.normal(0, 1e-4, 10) for k, b in zip(other, base)}}
    effect, claimed_mean, other_mean = _effect(claim, data, {"claimed": claimed, "other": other})
    assert len(effect.groups) == 3 and all(len(g) == 10 for g in effect.groups)
    assert effect.mean == pytest.approx(0.004, abs=1e-4)  # ...so the pairs see 4 mrad
    assert other_mean - claimed_mean == pytest.approx(0.004, abs=1e-4)
    assert effect.floor_high == pytest.approx(2 * math.pi / 2880)
    [decision] = decide([effect])
    assert VERDICTS[decision.outcome] == "supported"


def test_a_rival_pairs_every_tuning_with_every_one_and_a_sign_flip_undecides():
    [claim] = [c for c in load_claims() if c.id == "lower_effort_than_smc"]
    claimed, rival = _keys("IPBSMC"), _keys("SMC")
    data = {k: np.log(np.full(10, 1000.0)) + 0.01 * np.arange(10) for k in claimed}
    data.update({k: np.log(np.full(10, 1300.0 if k.tuning != 2 else 900.0)) + 0.01 * np.arange(10)
                 for k in rival})
    effect, _, _ = _effect(claim, data, {"claimed": claimed, "other": rival})
    assert len(effect.groups) == 9
    [decision] = decide([effect])
    assert decision.outcome == "undecided"  # SMC's second tuning spends less: not for every tuning
    data.update({k: np.log(np.full(10, 1300.0)) + 0.01 * np.arange(10) for k in rival})
    [decision] = decide([_effect(claim, data, {"claimed": claimed, "other": rival})[0]])
    assert decision.outcome == "above"
    assert shown(claim.figure, decision.mean) == pytest.approx(30.0)


def test_a_bound_a_refutation_and_plant_draws():
    claims = {c.id: c for c in load_claims()}
    keys = _keys("IPBSMC")
    data = {k: np.array([1.0, 1.1, 1.05, 0.95]) for k in keys}
    effect, _, other = _effect(claims["settling_about_2s"], data, {"claimed": keys})
    assert other == 2.5 and effect.mean == pytest.approx(1.475)
    assert decide([effect])[0].outcome == "above"
    # an ablation that changes nothing beyond a thousandth of a count: refuted
    other_keys = _keys("ablation")
    same = {**{k: np.full(10, 0.02) + 1e-3 * np.arange(10) for k in keys},
            **{k: np.full(10, 0.02) + 1e-3 * np.arange(10) + 1e-6 for k in other_keys}}
    [d] = decide([_effect(claims["passivity_tracking"], same,
                          {"claimed": keys, "other": other_keys})[0]])
    assert VERDICTS[d.outcome] == "refuted" and d.high < claims["passivity_tracking"].figure.floor(
        load_scenario("claims_passivity"))
    # draws: each arm's degradation from its own plant, run by run
    nominal = {k: np.zeros(4) for k in _keys("IPBSMC_nominal") + _keys("ablation_nominal")}
    drawn = {**{k: np.full(4, 0.010) for k in keys}, **{k: np.full(4, 0.030) for k in other_keys}}
    arms = {"claimed": keys, "other": other_keys, "claimed_nominal": _keys("IPBSMC_nominal"),
            "other_nominal": _keys("ablation_nominal")}
    effect, _, _ = _effect(claims["robust_to_model_uncertainty"], {**nominal, **drawn}, arms)
    assert effect.mean == pytest.approx(0.020)


def test_the_power_table_has_the_default_cases_then_each_claims_scenario():
    claims = load_claims()
    scenarios = power_scenarios(claims)
    names = [s.name for s in scenarios]
    assert names[:2] == list(DEFAULT_BOUNDS)
    assert {"claims_passivity", "claims_disturbance", "claims_reaching", "claims_sliding"} <= set(names)
    reaching = next(s for s in scenarios if s.name == "claims_reaching")
    assert reaching.settings == {"phi": 0.05}
    assert reaching.figures == (*BASE_FIGURES, "outside_layer")


def test_the_default_studys_bounds():
    good = {"theta.steady_state_band": 0.01, "psi.steady_state_band": 0.049,
            "theta.settling_time": 1.0, "psi.settling_time": 3.0,
            "Vp.saturated_fraction": 0.0, "Vy.saturated_fraction": 0.0,
            "theta.oscillation_amplitude": 0.001, "psi.oscillation_amplitude": 0.0099}
    assert failed_checks(DEFAULT_BOUNDS["undisturbed"], good) == []
    bad = {**good, "psi.steady_state_band": 0.06, "theta.settling_time": math.nan,
           "Vy.saturated_fraction": 0.01}
    failed = failed_checks(DEFAULT_BOUNDS["undisturbed"], bad)
    assert len(failed) == 3 and "steady |e| psi" in failed[1] and "settling theta" in failed[0]
    assert failed_checks(DEFAULT_BOUNDS["disturbed"], {**good, "psi.steady_state_band": 0.06}) == []
    cycle = failed_checks(DEFAULT_BOUNDS["disturbed"], {**good, "psi.oscillation_amplitude": 0.02})
    assert cycle == ["psi oscillates by 0.02 rad > 0.01"]
    assert margin_failures({"theta": 0.057, "psi": 0.021}, False) == []
    assert margin_failures({"theta": 0.057, "psi": 0.007}, False) == ["delay margin psi 7 ms < 20 ms"]
    assert margin_failures({"theta": math.nan, "psi": 0.05}, True) == [
        "the linearised closed loop is unstable"]
