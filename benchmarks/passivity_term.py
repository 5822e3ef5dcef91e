"""How large IPBSMC's passivity term -1/2 M' s is on a run, against the switching gain.

    python benchmarks/passivity_term.py [--scenario passivity]

Runs the scenario (IPBSMC, its gains) and, from what the controller was given at each step
(theta, the estimated theta_dot) and its s_psi, evaluates |1/2 M'_yy s_psi| with M'_yy =
-2 (m_h l_cm^2 + Jy_pitch) sin(theta) cos(theta) theta' of the controller's model. Prints
its maximum and RMS beside gamma_psi, beside the switching torque the law applied at the
same steps, |gamma_psi tanh(s_psi / phi)| (below gamma wherever s is inside the boundary
layer), and M'_yy's maximum. Asserts nothing.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from cosim.master.runner import run_scenario
from cosim.scenarios.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="passivity")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    model = scenario.controller_model()
    result = run_scenario(scenario, progress=False)
    c = result.columns
    k = model.m_h * model.l_cm**2 + model.Jy_pitch
    m_dot = -2.0 * k * np.sin(c["theta"]) * np.cos(c["theta"]) * c["theta_dot"]
    term = 0.5 * np.abs(m_dot * c["s_psi"])
    gamma = result.switching.get("gamma_psi", math.nan)
    phi = result.switching.get("phi", math.nan)
    switching = gamma * np.abs(np.tanh(c["s_psi"] / phi))
    ratio = term / np.maximum(switching, 1e-300)
    print(f"{scenario.name}: {result.status}, {len(term)} steps")
    print(f"max |M'_yy| {np.max(np.abs(m_dot)):.3g} kg*m^2/s, max |s_psi| {np.max(np.abs(c['s_psi'])):.3g} rad/s")
    print(f"|1/2 M'_yy s_psi|: max {term.max():.3g} N*m, RMS {math.sqrt(np.mean(term**2)):.3g} N*m; "
          f"gamma_psi {gamma:.3g} N*m (max / gamma {term.max() / gamma:.3f})")
    print(f"against the switching torque applied at the same step, |gamma tanh(s/phi)| (phi "
          f"{phi:.3g} rad/s): median {np.median(ratio):.3f}, 95th percentile "
          f"{np.percentile(ratio, 95):.3f}")


if __name__ == "__main__":
    main()
