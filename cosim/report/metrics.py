"""Performance metrics of one run, with one integration rule and stated windows.

Samples are the communication points t_k (rows of the result). Integrals use the
rectangle rule of the zero-order hold the master applies, sum(x_k * h): exact for the
held voltages, and what a discrete-time controller sees of the errors.

A run is judged on what the plant really did: the axis groups ``theta`` and ``psi`` use
the true angle (the plant's ``theta_true`` output) where the run recorded it, else the
angle the controller was given (a plant without true outputs). Beside them,
``theta_measured`` and ``psi_measured`` hold the same tracking metrics on the angle the
controller was given (encoder, or estimator output): what a lab's own logs would show.

Tracking, per axis (e = angle - reference, rad):
    rmse, iae = sum|e| h, ise = sum e^2 h, itae = sum t|e| h, max_abs_error,
    steady_state_band = max|e| for t >= steady_state_from,
    settling_time = first t after which |e| stays <= settling_band (nan if never),
    overshoot = the largest excursion past the reference, opposite to the initial error,
        in the first lobe after the error first changes sign (rad; 0 if it never does: a
        step response's overshoot, not a late excursion of the steady state).
Sliding and sensing, per axis (true groups only; nan where a signal is missing):
    s_sign_changes_per_s = sign changes of the controller's s per second of run,
    boundary_layer_fraction = share of steps with |s| < phi (the controller's boundary
        layer; nan for a controller without one),
    rate_error_rms = RMS of (rate the controller was given - true rate), rad/s.
Per voltage (V, the command the controller sent, after its limit):
    peak_abs, effort = sum V^2 h (V^2 s), total_variation = sum |V_k+1 - V_k| (V),
    saturated_fraction = share of steps with |V| >= 0.999 V_max,
    power_above_10hz = mean square of the voltage's content above 10 Hz (V^2, from the
        discrete Fourier transform of the whole run: chattering shows here).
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
    overshoot = first_overshoot(e)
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


CHATTER_FREQUENCY = 10.0
"""Hz: voltage content above this is counted as chattering (power_above_10hz)."""


def power_above(v: np.ndarray, h: float, frequency: float) -> float:
    """Mean square (V^2) of the part of ``v`` above ``frequency`` Hz (Parseval on the DFT)."""
    if len(v) < 2:
        return math.nan
    spectrum = np.fft.rfft(v)
    above = np.fft.rfftfreq(len(v), h) > frequency
    weights = np.where(np.arange(len(spectrum)) == 0, 1.0, 2.0)
    if len(v) % 2 == 0:
        weights[-1] = 1.0  # the Nyquist bin appears once
    return float(np.sum(weights[above] * np.abs(spectrum[above]) ** 2) / len(v) ** 2)


def first_overshoot(e: np.ndarray) -> float:
    """How far ``e`` goes past 0, opposite to its initial sign, before it turns back."""
    initial_sign = np.sign(e[0]) if e[0] != 0 else 1.0
    past = -initial_sign * e  # > 0 once the reference is passed
    crossed = np.nonzero(past > 0)[0]
    if len(crossed) == 0:
        return 0.0
    lobe = past[crossed[0]:]
    back = np.nonzero(lobe <= 0)[0]
    return float(np.max(lobe[:back[0]] if len(back) else lobe))


def voltage_metrics(v: np.ndarray, h: float, v_max: float) -> dict[str, float]:
    """Effort and chattering metrics of one motor voltage (see the module docstring)."""
    saturated = (np.abs(v) >= 0.999 * v_max) if math.isfinite(v_max) else np.zeros(len(v), bool)
    return {
        "peak_abs": float(np.max(np.abs(v))),
        "effort": float(np.sum(v * v) * h),
        "total_variation": float(np.sum(np.abs(np.diff(v)))),
        "saturated_fraction": float(np.mean(saturated)),
        "power_above_10hz": power_above(v, h, CHATTER_FREQUENCY),
    }


def sliding_metrics(s: np.ndarray | None, rate_error: np.ndarray | None, h: float,
                    boundary_layer: float) -> dict[str, float]:
    """Sliding-variable and rate-estimate metrics of one axis (see the module docstring)."""
    out = {"s_sign_changes_per_s": math.nan, "boundary_layer_fraction": math.nan,
           "rate_error_rms": math.nan}
    if s is not None and len(s) > 1:
        signs = np.sign(s[s != 0])  # a crossing through an exact 0 is one sign change
        out["s_sign_changes_per_s"] = float(np.count_nonzero(signs[1:] * signs[:-1] < 0)
                                            / (len(s) * h))
        if math.isfinite(boundary_layer) and boundary_layer > 0:
            out["boundary_layer_fraction"] = float(np.mean(np.abs(s) < boundary_layer))
    if rate_error is not None and len(rate_error):
        out["rate_error_rms"] = float(np.sqrt(np.mean(rate_error * rate_error)))
    return out


def run_metrics(result: dict[str, np.ndarray], h: float, v_max: float,
                settling_band: float, steady_state_from: float,
                boundary_layer: float = math.nan) -> dict[str, dict[str, float]]:
    """All metrics of a run: keys ``theta``, ``psi`` (true state), ``theta_measured``,
    ``psi_measured`` (what the controller was given), ``Vp``, ``Vy``. ``boundary_layer``
    is the controller's phi (rad/s; nan: it has none)."""
    t = result["time"]
    metrics = {}
    for axis in ("theta", "psi"):
        reference = result[f"{axis}_ref"]
        true = result.get(f"{axis}_true", result[axis])
        metrics[axis] = axis_metrics(t, true - reference, h, settling_band, steady_state_from)
        true_rate = result.get(f"{axis}_dot_true")
        rate_error = (result[f"{axis}_dot"] - true_rate
                      if true_rate is not None and f"{axis}_dot" in result else None)
        metrics[axis].update(sliding_metrics(result.get(f"s_{axis}"), rate_error, h,
                                             boundary_layer))
        metrics[f"{axis}_measured"] = axis_metrics(t, result[axis] - reference, h,
                                                   settling_band, steady_state_from)
    for volt in ("Vp", "Vy"):
        metrics[volt] = voltage_metrics(result[volt], h, v_max)
    return metrics


AXIS_METRICS = ("rmse", "iae", "ise", "itae", "max_abs_error", "steady_state_band",
                "settling_time", "overshoot")
SLIDING_METRICS = ("s_sign_changes_per_s", "boundary_layer_fraction", "rate_error_rms")
VOLTAGE_METRICS = ("peak_abs", "effort", "total_variation", "saturated_fraction",
                   "power_above_10hz")
METRIC_NAMES = tuple([f"{axis}.{m}" for axis in ("theta", "psi")
                      for m in (*AXIS_METRICS, *SLIDING_METRICS)]
                     + [f"{axis}_measured.{m}" for axis in ("theta", "psi") for m in AXIS_METRICS]
                     + [f"{volt}.{m}" for volt in ("Vp", "Vy") for m in VOLTAGE_METRICS])
"""Flat names of every metric of :func:`run_metrics` (``theta.iae``, ``Vp.peak_abs``...)."""


def flatten(metrics: dict[str, dict[str, float]]) -> dict[str, float]:
    """:func:`run_metrics` output as ``{"theta.iae": ..., ...}`` in :data:`METRIC_NAMES` order."""
    return {name: metrics[group][key]
            for name in METRIC_NAMES for group, key in [name.split(".", 1)]}
