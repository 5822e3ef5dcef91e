"""Performance metrics of one run, with one integration rule and stated windows.

Samples are the communication points t_k (rows of the result). Integrals use the
rectangle rule of the zero-order hold the master applies, sum(x_k * h): exact for the
held voltages, and what a discrete-time controller sees of the errors.

Per axis (e = measured angle - reference, rad):
    rmse, iae = sum|e| h, ise = sum e^2 h, itae = sum t|e| h, max_abs_error,
    steady_state_band = max|e| for t >= steady_state_from,
    settling_time = first t after which |e| stays <= settling_band (nan if never),
    overshoot = max(0, max over one sign of (e * sign of the initial error)) (rad; the
        largest excursion past the reference, opposite to the initial error).
Per voltage (V, the command the controller sent, after its limit):
    peak_abs, effort = sum V^2 h (V^2 s), total_variation = sum |V_k+1 - V_k| (V),
    saturated_fraction = share of steps with |V| >= 0.999 V_max.
"""
from __future__ import annotations

import math

import numpy as np


def axis_metrics(t: np.ndarray, e: np.ndarray, h: float, settling_band: float,
                 steady_state_from: float) -> dict[str, float]:
    """Tracking metrics of one axis (see the module docstring)."""
    abs_e = np.abs(e)
    outside = np.nonzero(abs_e > settling_band)[0]
    if len(outside) == 0:
        settling = float(t[0])
    elif outside[-1] == len(e) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    steady = abs_e[t >= steady_state_from]
    initial_sign = np.sign(e[0]) if e[0] != 0 else 1.0
    overshoot = float(max(0.0, np.max(-initial_sign * e)))
    return {
        "rmse": float(np.sqrt(np.mean(e * e))),
        "iae": float(np.sum(abs_e) * h),
        "ise": float(np.sum(e * e) * h),
        "itae": float(np.sum(t * abs_e) * h),
        "max_abs_error": float(np.max(abs_e)),
        "steady_state_band": float(np.max(steady)) if len(steady) else math.nan,
        "settling_time": settling,
        "overshoot": overshoot,
    }


def voltage_metrics(v: np.ndarray, h: float, v_max: float) -> dict[str, float]:
    """Effort metrics of one motor voltage (see the module docstring)."""
    saturated = (np.abs(v) >= 0.999 * v_max) if math.isfinite(v_max) else np.zeros(len(v), bool)
    return {
        "peak_abs": float(np.max(np.abs(v))),
        "effort": float(np.sum(v * v) * h),
        "total_variation": float(np.sum(np.abs(np.diff(v)))),
        "saturated_fraction": float(np.mean(saturated)),
    }


def run_metrics(result: dict[str, np.ndarray], h: float, v_max: float,
                settling_band: float, steady_state_from: float) -> dict[str, dict[str, float]]:
    """All metrics of a run: keys ``theta``, ``psi``, ``Vp``, ``Vy``."""
    t = result["time"]
    metrics = {}
    for axis in ("theta", "psi"):
        e = result[axis] - result[f"{axis}_ref"]
        metrics[axis] = axis_metrics(t, e, h, settling_band, steady_state_from)
    for volt in ("Vp", "Vy"):
        metrics[volt] = voltage_metrics(result[volt], h, v_max)
    return metrics


AXIS_METRICS = ("rmse", "iae", "ise", "itae", "max_abs_error", "steady_state_band",
                "settling_time", "overshoot")
VOLTAGE_METRICS = ("peak_abs", "effort", "total_variation", "saturated_fraction")
METRIC_NAMES = tuple([f"{axis}.{m}" for axis in ("theta", "psi") for m in AXIS_METRICS]
                     + [f"{volt}.{m}" for volt in ("Vp", "Vy") for m in VOLTAGE_METRICS])
"""Flat names of every metric of :func:`run_metrics` (``theta.iae``, ``Vp.peak_abs``...)."""


def flatten(metrics: dict[str, dict[str, float]]) -> dict[str, float]:
    """:func:`run_metrics` output as ``{"theta.iae": ..., ...}`` in :data:`METRIC_NAMES` order."""
    return {name: metrics[group][key]
            for name in METRIC_NAMES for group, key in [name.split(".", 1)]}
