"""``--preset paper``: the scenario with Table 1 as printed, with and without the 24 V limit."""
from __future__ import annotations

import math

from fmu_src.parameters import load_parameter_set

from .scenario import Scenario

PRESETS = ("aero2", "paper")


def paper_holding_voltage() -> float:
    """Front-motor voltage (V) that holds theta = 0 with zero yaw torque on the paper set:
    the solution of D_t Lambda u = [m_h g l_cm, 0]."""
    p = load_parameter_set("paper")
    gravity = p.m_h * p.g * p.l_cm
    return p.Kyy * gravity / (p.D_t * p.thrust_determinant)


def preset_variants(scenario: Scenario, preset: str) -> list[tuple[str, Scenario, str | None]]:
    """(label, scenario, warning) per run the preset asks for."""
    if preset == "aero2":
        return [(scenario.name, scenario, None)]
    warning = (f"preset 'paper' runs Table 1 as printed: holding theta = 0 needs "
               f"Vp = {paper_holding_voltage():.0f} V, about 80 times the Aero 2's 24 V. "
               "This parameter set is not physically realisable (see docs/model.md).")
    variants = []
    for label, v_max in (("unlimited", math.inf), ("24V", 24.0)):
        variant = scenario.with_changes(
            name=f"{scenario.name}_paper_{label}", plant_set="paper", controller_set="paper",
            plant_values={**scenario.plant_values, "V_max": v_max},
            controller_values={**scenario.controller_values, "V_max": v_max})
        variants.append((variant.name, variant, warning))
    return variants
