"""The controllers a comparison or a margin study runs, each as a scenario: its FMU, its
gains (``default`` or ``tuned``) and, for a variant, the parameters it changes.

- ``default``: each controller's own defaults (IPBSMC's are the scenarios');
- ``tuned``: ``cosim/scenarios/gains/<NAME>_tuned.toml``, each found by ``python -m cosim
  tune`` on the same objective with the same budget (``cosim/studies/tune_<name>.toml``);
- a variant (:data:`VARIANTS`) is its FMU with its gains and some parameters changed: the
  ablation ``IPBSMC_no_passivity`` is IPBSMC, tuned gains and all, without -1/2 M' s.
"""
from __future__ import annotations

from pathlib import Path

from cosim.exceptions import ConfigError
from .scenario import Scenario, apply_gains

CONTROLLERS = ("IPBSMC", "PID", "LQR", "SMC")
VARIANTS = {"IPBSMC_no_passivity": ("IPBSMC", {"passivity_term": False})}
"""Controllers that are another's FMU and gains with some parameters changed."""
GAINS = ("default", "tuned")
GAINS_DIR = Path(__file__).parent / "gains"


def gains_file(controller: str, gains: str) -> Path | None:
    """The shipped gains file of ``controller`` (None: its defaults)."""
    if gains == "default":
        return None
    path = GAINS_DIR / f"{controller}_{gains}.toml"
    if not path.is_file():
        raise ConfigError(f"--gains {gains}: no {path.name} in {GAINS_DIR}")
    return path


def controller_scenario(base: Scenario, controller: str, gains: str) -> tuple[Scenario, str]:
    """``base`` run by ``controller`` (a name of :data:`CONTROLLERS` or :data:`VARIANTS`)
    with its ``gains``; returns the scenario and the controller's FMU name."""
    fmu, changed = VARIANTS.get(controller, (controller, {}))
    scenario = base.for_controller(fmu)
    path = gains_file(fmu, gains)
    if path is not None:
        scenario = apply_gains(scenario, path)
    if changed:
        scenario = scenario.with_changes(controller_values={**scenario.controller_values, **changed})
    return scenario, fmu
