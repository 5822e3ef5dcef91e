"""The controllers' gains and tunings (cosim.scenarios.controllers): which file each
tuning reads, for a controller and for a variant of it, and the mistakes refused."""
from __future__ import annotations

import re

import pytest

from cosim.exceptions import ConfigError
from cosim.scenarios import controllers
from cosim.scenarios.controllers import CONTROLLERS, TUNING_SEEDS, controller_scenario, tunings
from cosim.scenarios.scenario import load_scenario


@pytest.fixture
def gains_dir(tmp_path, monkeypatch):
    """IPBSMC's best tuning (lambda_theta 1.5) and its three seeds (11, 12, 13); PID's
    first seed only."""
    for name, value in [("IPBSMC_tuned", 1.5), ("IPBSMC_tuned_seed1", 11.0),
                        ("IPBSMC_tuned_seed2", 12.0), ("IPBSMC_tuned_seed3", 13.0)]:
        (tmp_path / f"{name}.toml").write_text(f"[controller]\nlambda_theta = {value}\n")
    (tmp_path / "PID_tuned_seed1.toml").write_text("[controller]\nkp_theta = 0.1\n")
    monkeypatch.setattr(controllers, "GAINS_DIR", tmp_path)
    return tmp_path


def test_each_tuning_reads_its_own_file(gains_dir):
    base = load_scenario("disturbed")
    assert TUNING_SEEDS == (1, 2, 3)
    assert tunings("IPBSMC", "tuned") == (1, 2, 3)
    assert tunings("IPBSMC", "default") == tunings("PID", "default") == (None,)

    def gain(controller, gains, tuning=None):
        scenario, fmu = controller_scenario(base, controller, gains, tuning)
        return fmu, scenario.controller_values.get("lambda_theta"), scenario.controller_values

    assert gain("IPBSMC", "tuned")[:2] == ("IPBSMC", 1.5)  # the best
    assert [gain("IPBSMC", "tuned", k)[1] for k in (1, 2, 3)] == [11.0, 12.0, 13.0]
    assert gain("IPBSMC", "default")[1] == base.controller_values["lambda_theta"]  # the scenario's
    # the ablation takes its FMU's tunings, with its own change on top
    assert tunings("IPBSMC_no_passivity", "tuned") == (1, 2, 3)
    fmu, value, values = gain("IPBSMC_no_passivity", "tuned", 3)
    assert (fmu, value, values["passivity_term"]) == ("IPBSMC", 13.0, False)
    assert gain("PID", "tuned", 1)[2] == {"kp_theta": 0.1}  # IPBSMC's gains dropped


def test_a_missing_tuning_or_a_tuning_of_the_defaults_is_refused(gains_dir):
    with pytest.raises(ConfigError, match="no PID_tuned_seed2.toml"):
        tunings("PID", "tuned")
    with pytest.raises(ConfigError, match="no PID_tuned.toml"):
        controller_scenario(load_scenario("disturbed"), "PID", "tuned")
    with pytest.raises(ConfigError, match="--gains default has no tuning 1"):
        controller_scenario(load_scenario("disturbed"), "IPBSMC", "default", 1)


def test_every_controller_ships_three_tunings_and_the_best_of_them():
    """<NAME>_tuned_seed<k>.toml for k = 1, 2, 3, each saying its command, seed and
    objective; <NAME>_tuned.toml is the one of lowest objective, with a line saying so."""
    for name in CONTROLLERS:
        assert tunings(name, "tuned") == TUNING_SEEDS
        texts = {k: (controllers.GAINS_DIR / f"{name}_tuned_seed{k}.toml").read_text()
                 for k in TUNING_SEEDS}
        objectives = {}
        for k, text in texts.items():
            assert (f"'python -m cosim tune tune_{name.lower()} --optimizer-seeds 3', optimiser "
                    f"seed {k}, on scenario 'realistic'") in text, name
            assert "J = 1 IAE + 10 steady + 1e-05 effort + 1e-05 TV" in text, name
            objectives[k] = float(re.search(r"objective ([0-9.]+),", text).group(1))
        best = min(objectives, key=objectives.get)
        first, rest = (controllers.GAINS_DIR / f"{name}_tuned.toml").read_text().split("\n", 1)
        assert f"seed {best}'s" in first and rest == texts[best], name
