"""How much a claim's scenario excites the term the claim is about: one run of the claimed
arm (its first tuning, noise seed 1) in process, over the whole run (the claims scenarios
start on the reference, but for the reaching phase's, whose run is the transient), the law's
torques term by term (:meth:`fmu_src.control.IPBSMCLaw.terms`) along what the controller was given,
their RMS beside the switching term's and the total torque's, and how often s leaves the
boundary layer. A term that stays a small share of the torque cannot show a large effect:
the verdict's reason says so."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cosim.master.runner import run_scenario
from fmu_src.control import GAIN_NAMES, IPBSMCGains, IPBSMCLaw

from .plan import ArmKey, Planner

AXES = ("theta", "psi")
TERM_NAMES = {"passivity": "-1/2 M' s", "switching": "gamma sigma(s)",
              "inertial": "-M (lambda e' + lambda_i e - q_d'')", "coriolis": "C q'"}


def law_terms(columns: dict[str, np.ndarray], law: IPBSMCLaw) -> dict[str, np.ndarray]:
    """Each term of eq. 17 at every recorded step, (steps, 2) N*m, from the signals the
    controller was given and its outputs."""
    rows = zip(columns["theta"], columns["theta_dot"], columns["psi_dot"], columns["e_theta"],
               columns["e_psi"], columns["theta_dot"] - columns["theta_ref_dot"],
               columns["psi_dot"] - columns["psi_ref_dot"], columns["theta_ref_ddot"],
               columns["psi_ref_ddot"], columns["s_theta"], columns["s_psi"])
    out: dict[str, list] = {}
    for row in rows:
        for name, pair in law.terms(*(float(v) for v in row)).items():
            out.setdefault(name, []).append(pair)
    return {name: np.array(pairs) for name, pairs in out.items()}


def excitation_of(columns: dict[str, np.ndarray], law: IPBSMCLaw, t_from: float) -> dict[str, Any]:
    """RMS per axis (N*m) of every term, of the total torque D_t Lambda V, and the share of
    steps with |s| > phi, over t >= ``t_from``."""
    window = columns["time"] >= t_from
    terms = {name: values[window] for name, values in law_terms(columns, law).items()}
    d = law.dynamics
    vp, vy = columns["Vp"][window], columns["Vy"][window]
    torque = np.column_stack([d.b_pp * vp + d.b_py * vy, d.b_yp * vp + d.b_yy * vy])

    def rms(x: np.ndarray) -> list[float]:
        return [float(np.sqrt(np.mean(x[:, i] ** 2))) if len(x) else math.nan for i in range(2)]

    phi = law.gains.phi
    return {"from_s": t_from, "rms_torque_Nm": {name: rms(v) for name, v in terms.items()},
            "rms_total_torque_Nm": rms(torque),
            "outside_layer_share": [float(np.mean(np.abs(columns[f"s_{a}"][window]) > phi))
                                    if window.any() else math.nan for a in AXES]}


def summary(term: str, figures: dict[str, Any]) -> str:
    """One sentence: the term's RMS as a share of the total torque (and, but for the
    switching term itself, of gamma sigma(s)), on the axis where it is largest."""
    rms = figures["rms_torque_Nm"]
    axis = int(np.argmax(rms[term]))
    share_total = rms[term][axis] / figures["rms_total_torque_Nm"][axis]
    what = f"{TERM_NAMES[term]} is {100 * share_total:.3g} % of the {AXES[axis]} torque (RMS)"
    if term == "switching":
        outside = " / ".join(f"{100 * x:.3g} %" for x in figures["outside_layer_share"])
        return f"{what}, s outside the boundary layer in {outside} of the steps (pitch / yaw)"
    switching = rms["switching"][axis]
    return what + (f" and {100 * rms[term][axis] / switching:.3g} % of gamma sigma(s)"
                   if term == "passivity" and switching else "")


def measure(planner: Planner, keys: dict[str, ArmKey], terms: dict[str, str],
            fmu_dir: Path) -> dict[str, dict[str, Any]]:
    """For each claim id in ``keys`` (its claimed arm) with a term in ``terms``: the
    excitation figures of the arm's first run and the one-line summary."""
    cache: dict[ArmKey, dict[str, Any]] = {}
    out = {}
    for claim_id, key in keys.items():
        if claim_id not in terms:
            continue
        if key not in cache:
            arm = planner.arms[key]
            first = arm.tasks[0]
            scenario = first.scenario
            if first.disturbance_std is not None:  # the run's own noise, not a new calibration
                scenario = scenario.with_changes(
                    disturbance=replace(scenario.disturbance, std=first.disturbance_std))
            result = run_scenario(scenario, arm.prepared.spec, fmu_dir, progress=False)
            gains = IPBSMCGains(**{k: v for k, v in scenario.controller_values.items()
                                   if k in GAIN_NAMES})
            law = IPBSMCLaw(scenario.controller_model(), gains)
            cache[key] = {"scenario": key.label, **excitation_of(result.columns, law, 0.0)}
        figures = cache[key]
        out[claim_id] = {**figures, "term": terms[claim_id],
                         "summary": summary(terms[claim_id], figures)}
    return out
