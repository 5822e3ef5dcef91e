"""The controllers a comparison or a margin study runs, each as a scenario: its FMU, its
gains (``default`` or ``tuned``, and which tuning) and, for a variant, the parameters it
changes.

- ``default``: each controller's own defaults (IPBSMC's are the scenarios'); one "tuning";
- ``tuned``: the shipped tunings, each found by ``python -m cosim tune tune_<name>
  --optimizer-seeds 3`` on the same objective with the same budget
  (``cosim/studies/tune_<name>.toml``): ``cosim/scenarios/gains/<NAME>_tuned_seed<k>.toml``
  for optimiser seed k of :data:`TUNING_SEEDS`, and ``<NAME>_tuned.toml``, the best of them
  (the one ``--gains tuned`` with one tuning, the margin studies and the scenarios'
  ``[controller]`` tables use);
- a variant (:data:`VARIANTS`) is its FMU with its gains and some parameters changed: the
  ablation ``IPBSMC_no_passivity`` is IPBSMC, tuned gains and all, without -1/2 M' s; its
  tunings are its FMU's.
"""
from __future__ import annotations

from pathlib import Path

from cosim.exceptions import ConfigError
from .limits import CONTROLLER_FMUS
from .scenario import Scenario, apply_gains

CONTROLLERS = CONTROLLER_FMUS
VARIANTS = {"IPBSMC_no_passivity": ("IPBSMC", {"passivity_term": False})}
"""Controllers that are another's FMU and gains with some parameters changed."""
GAINS = ("default", "tuned")
GAINS_DIR = Path(__file__).parent / "gains"
TUNING_SEEDS = (1, 2, 3)
"""The optimiser seeds of the shipped tunings of every controller."""


def fmu_of(controller: str) -> str:
    """The FMU a controller of :data:`CONTROLLERS` or :data:`VARIANTS` runs."""
    return VARIANTS.get(controller, (controller, {}))[0]


def gains_file(controller: str, gains: str, tuning: int | None = None) -> Path | None:
    """The shipped gains file of the FMU ``controller``: None for its defaults; with
    ``tuning`` k, the tuning of optimiser seed k, else the best one."""
    if gains == "default":
        if tuning is not None:
            raise ConfigError(f"--gains default has no tuning {tuning}: it is one set, the defaults")
        return None
    name = f"{controller}_{gains}" + ("" if tuning is None else f"_seed{tuning}")
    path = GAINS_DIR / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(f"--gains {gains}: no {path.name} in {GAINS_DIR}")
    return path


def tunings(controller: str, gains: str) -> tuple[int | None, ...]:
    """The tunings of ``controller`` (a name of :data:`CONTROLLERS` or :data:`VARIANTS`)
    with ``gains``, for :func:`controller_scenario`'s ``tuning``: :data:`TUNING_SEEDS` for
    ``tuned`` (every file checked to be there), ``(None,)`` for ``default`` (the defaults,
    one entry)."""
    if gains == "default":
        return (None,)
    for seed in TUNING_SEEDS:
        gains_file(fmu_of(controller), gains, seed)
    return TUNING_SEEDS


def controller_scenario(base: Scenario, controller: str, gains: str,
                        tuning: int | None = None) -> tuple[Scenario, str]:
    """``base`` run by ``controller`` (a name of :data:`CONTROLLERS` or :data:`VARIANTS`)
    with its ``gains``: ``tuning`` None the best tuning (``<NAME>_tuned.toml``) or the
    defaults, k the tuning of optimiser seed k (``<NAME>_tuned_seed<k>.toml``); a variant
    takes its FMU's. Returns the scenario and the controller's FMU name."""
    fmu = fmu_of(controller)
    changed = VARIANTS.get(controller, (controller, {}))[1]
    scenario = base.for_controller(fmu)
    path = gains_file(fmu, gains, tuning)
    if path is not None:
        scenario = apply_gains(scenario, path)
    if changed:
        scenario = scenario.with_changes(controller_values={**scenario.controller_values, **changed})
    return scenario, fmu
