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
    steady_state_band_4s = max|e| for t >= 4 s, and settling_time_100mrad = first t after
        which |e| stays <= 0.1 rad: the windows of the paper's hardware figures ("below 0.1
        rad within 4 s", its section 5), whatever the scenario's own windows,
    overshoot = the largest excursion past the reference, opposite to the initial error,
        in the first lobe after the error first changes sign (rad; 0 if it never does: a
        step response's overshoot, not a late excursion of the steady state).
Sliding and sensing, per axis (true groups only; nan where a signal is missing):
    s_sign_changes_per_s = sign changes of the controller's s per second of run,
    boundary_layer_fraction = share of steps with |s| < phi (the controller's boundary
        layer; nan for a controller without one),
    rate_error_rms = RMS of (rate the controller was given - true rate), rad/s.
Oscillation, per axis (true groups only; :mod:`cosim.report.oscillation`): a sustained
    oscillation of e in the steady window (t >= steady_state_from, its last 20 s):
    oscillation_amplitude (rad), exceeded for 80 % of that window, at
    oscillation_frequency (rad/s), the strongest component from 0.2 to 5 Hz.
Per voltage (V, the command the controller sent, after its limit):
    peak_abs, effort = sum V^2 h (V^2 s), total_variation = sum |V_k+1 - V_k| (V),
    saturated_fraction = share of steps with |V| >= 0.999 V_max,
    saturated_fraction_steady = the same share among the steps with t >= steady_state_from
        (the steady error's window): a start-up transient does not count, and a stationary
        behaviour gives the same share whatever the run's length (nan: no such step),
    power_above_10hz = mean square of the voltage's content above 10 Hz (V^2): of its
        output through a 4th-order Butterworth high-pass at 10 Hz started at rest on the
        first sample (a constant voltage gives 0); chattering shows here. nan where 10 Hz is
        at or above the Nyquist frequency 1/(2h).

Every metric is summed as the run goes (:class:`RunMetrics` is a sink of
:mod:`cosim.master.recording`): a run's metrics take the same memory whatever its length,
and fed in chunks or at once they agree to rounding (sums of chunks, not of the whole).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from cosim.master.recording import Layout

from .filters import SectionFilter, butterworth
from .oscillation import OSCILLATION_METRICS, Oscillation

CHATTER_FREQUENCY = 10.0
"""Hz: voltage content above this is counted as chattering (power_above_10hz)."""
SATURATED = 0.999
"""A step is saturated when |V| >= this share of V_max."""
HARDWARE_STEADY_FROM = 4.0
"""s: the paper's hardware runs reach their steady error "within 4 s" (its section 5):
the window of ``steady_state_band_4s``."""
HARDWARE_BAND = 0.1
"""rad: the band of the paper's hardware steady error ("below 0.1 rad"): the band of
``settling_time_100mrad``."""


def _max(running: float, chunk: np.ndarray) -> float:
    """The larger of a running maximum and a chunk's, nan once either is nan (as np.max
    of the whole run: a run that went to nan must not report its clean part's maximum)."""
    value = float(np.max(chunk))
    return value if math.isnan(value) or math.isnan(running) or value > running else running


class Overshoot:
    """How far e goes past 0, opposite to its initial sign, before it turns back."""

    def __init__(self) -> None:
        self.sign = 0.0  # of the first sample (0 before any)
        self.state = "before"  # before the crossing, in the lobe, or done
        self.peak = 0.0

    def add(self, e: np.ndarray) -> None:
        if not len(e) or self.state == "done":
            return
        if self.sign == 0.0:
            self.sign = np.sign(e[0]) if e[0] != 0 else 1.0
        past = -self.sign * e  # > 0 once the reference is passed
        if self.state == "before":
            crossed = np.nonzero(past > 0)[0]
            if not len(crossed):
                return
            self.state, past = "lobe", past[crossed[0]:]
        back = np.nonzero(past <= 0)[0]
        lobe = past[:back[0]] if len(back) else past
        if len(lobe):
            self.peak = _max(self.peak, lobe)
        if len(back):
            self.state = "done"

    @property
    def value(self) -> float:
        return self.peak if self.state != "before" else 0.0


class Settling:
    """The first t after which |e| stays within ``band`` (nan if the run ends outside it;
    the first sample's t if it never leaves), fed (t, |e|) chunk by chunk."""

    def __init__(self, band: float) -> None:
        self.band = band
        self.t_first = math.nan
        self.settled_at = math.nan  # t of the sample after the last one outside the band
        self.ever_outside = False
        self.last_outside = False  # the latest sample was outside

    def add(self, t: np.ndarray, abs_e: np.ndarray) -> None:
        if not len(abs_e):
            return
        if math.isnan(self.t_first):
            self.t_first = float(t[0])
        if self.last_outside:  # the previous chunk ended outside: this one's first sample follows
            self.settled_at = float(t[0])
        outside = np.nonzero(abs_e > self.band)[0]
        if len(outside):
            self.ever_outside = True
            last = outside[-1]
            self.last_outside = last == len(abs_e) - 1
            if not self.last_outside:
                self.settled_at = float(t[last + 1])
        else:
            self.last_outside = False

    @property
    def value(self) -> float:
        return (self.t_first if not self.ever_outside
                else math.nan if self.last_outside else self.settled_at)


class WindowMax:
    """max |e| for t >= ``start`` (nan: no sample so late), fed (t, |e|) chunk by chunk."""

    def __init__(self, start: float) -> None:
        self.start = start
        self.peak = -math.inf

    def add(self, t: np.ndarray, abs_e: np.ndarray) -> None:
        inside = abs_e[t >= self.start]
        if len(inside):
            self.peak = _max(self.peak, inside)

    @property
    def value(self) -> float:
        return self.peak if self.peak != -math.inf else math.nan


class AxisMetrics:
    """Tracking metrics of one axis (see the module docstring), fed (t, e) chunk by chunk."""

    def __init__(self, h: float, settling_band: float, steady_state_from: float) -> None:
        self.h = h
        self.n = 0
        self.sum_abs = self.sum_squares = self.sum_t_abs = 0.0
        self.max_abs = -math.inf
        self.steady = WindowMax(steady_state_from)
        self.settling = Settling(settling_band)
        self.hardware_steady = WindowMax(HARDWARE_STEADY_FROM)
        self.hardware_settling = Settling(HARDWARE_BAND)
        self.overshoot = Overshoot()

    def add(self, t: np.ndarray, e: np.ndarray) -> None:
        if not len(e):
            return
        abs_e = np.abs(e)
        for tracker in (self.steady, self.settling, self.hardware_steady, self.hardware_settling):
            tracker.add(t, abs_e)
        self.sum_abs += float(np.sum(abs_e))
        self.sum_squares += float(np.dot(e, e))
        self.sum_t_abs += float(np.dot(t, abs_e))
        self.max_abs = _max(self.max_abs, abs_e)
        self.overshoot.add(e)
        self.n += len(e)

    def result(self) -> dict[str, float]:
        if self.n == 0:
            return dict.fromkeys(AXIS_METRICS, math.nan)
        return {
            "rmse": math.sqrt(self.sum_squares / self.n),
            "iae": self.sum_abs * self.h,
            "ise": self.sum_squares * self.h,
            "itae": self.sum_t_abs * self.h,
            "max_abs_error": self.max_abs,
            "steady_state_band": self.steady.value,
            "settling_time": self.settling.value,
            "overshoot": self.overshoot.value,
            "steady_state_band_4s": self.hardware_steady.value,
            "settling_time_100mrad": self.hardware_settling.value,
        }


class SlidingMetrics:
    """Sliding-variable and rate-estimate metrics of one axis, fed chunk by chunk."""

    def __init__(self, h: float, boundary_layer: float) -> None:
        self.h, self.phi = h, boundary_layer
        self.n = 0
        self.last_sign = 0.0
        self.sign_changes = 0
        self.inside = 0
        self.rate_n = 0
        self.rate_squares = 0.0

    def add(self, s: np.ndarray | None, rate_error: np.ndarray | None) -> None:
        if s is not None and len(s):
            signs = np.sign(s[s != 0])  # a crossing through an exact 0 is one sign change
            if len(signs):
                if self.last_sign:
                    signs = np.concatenate(([self.last_sign], signs))
                self.sign_changes += int(np.count_nonzero(signs[1:] * signs[:-1] < 0))
                self.last_sign = float(signs[-1])
            if math.isfinite(self.phi) and self.phi > 0:
                self.inside += int(np.count_nonzero(np.abs(s) < self.phi))
            self.n += len(s)
        if rate_error is not None and len(rate_error):
            self.rate_squares += float(np.dot(rate_error, rate_error))
            self.rate_n += len(rate_error)

    def result(self) -> dict[str, float]:
        out = dict.fromkeys(SLIDING_METRICS, math.nan)
        if self.n > 1:
            out["s_sign_changes_per_s"] = self.sign_changes / (self.n * self.h)
            if math.isfinite(self.phi) and self.phi > 0:
                out["boundary_layer_fraction"] = self.inside / self.n
        if self.rate_n:
            out["rate_error_rms"] = math.sqrt(self.rate_squares / self.rate_n)
        return out


class HighPassPower:
    """Mean square of a signal above ``frequency`` Hz (the module docstring's definition)."""

    def __init__(self, h: float, frequency: float = CHATTER_FREQUENCY) -> None:
        self.filter = (SectionFilter(butterworth(4, frequency, 1.0 / h))
                       if frequency < 0.5 / h else None)
        self.n = 0
        self.sum_squares = 0.0

    def add(self, v: np.ndarray) -> None:
        if self.filter is None or not len(v):
            return
        y = self.filter(v)
        self.sum_squares += float(np.dot(y, y))
        self.n += len(v)

    @property
    def value(self) -> float:
        return self.sum_squares / self.n if self.n > 1 else math.nan


class VoltageMetrics:
    """Effort and chattering metrics of one motor voltage, fed (t, v) chunk by chunk."""

    def __init__(self, h: float, v_max: float, steady_from: float) -> None:
        self.h, self.v_max, self.steady_from = h, v_max, steady_from
        self.n = self.steady_n = 0
        self.peak = -math.inf
        self.sum_squares = self.variation = 0.0
        self.saturated = self.steady_saturated = 0
        self.last = math.nan
        self.power = HighPassPower(h)

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        if not len(v):
            return
        abs_v = np.abs(v)
        steady = t >= self.steady_from
        self.steady_n += int(np.count_nonzero(steady))
        self.peak = _max(self.peak, abs_v)
        self.sum_squares += float(np.dot(v, v))
        joined = np.concatenate(([self.last], v)) if self.n else v
        self.variation += float(np.sum(np.abs(np.diff(joined))))
        self.last = float(v[-1])
        if math.isfinite(self.v_max):
            at_limit = abs_v >= SATURATED * self.v_max
            self.saturated += int(np.count_nonzero(at_limit))
            self.steady_saturated += int(np.count_nonzero(at_limit & steady))
        self.power.add(v)
        self.n += len(v)

    def result(self) -> dict[str, float]:
        if self.n == 0:
            return dict.fromkeys(VOLTAGE_METRICS, math.nan)
        return {"peak_abs": self.peak, "effort": self.sum_squares * self.h,
                "total_variation": self.variation, "saturated_fraction": self.saturated / self.n,
                "saturated_fraction_steady": (self.steady_saturated / self.steady_n
                                              if self.steady_n else math.nan),
                "power_above_10hz": self.power.value}


class RunMetrics:
    """Sink (:mod:`cosim.master.recording`): every metric of a run, summed as it goes.

    Groups ``theta``, ``psi`` (true state), ``theta_measured``, ``psi_measured`` (what the
    controller was given), ``Vp``, ``Vy``; :meth:`result` after the run. The controller's
    phi comes from the layout (``boundary_layer`` overrides it; nan: it has none).
    ``late_from`` (s): :meth:`late_error` is max |e| of the true angles from then on.
    """

    def __init__(self, h: float, v_max: float, settling_band: float, steady_state_from: float,
                 boundary_layer: float | None = None, late_from: float = 15.0) -> None:
        self.h, self.v_max = h, v_max
        self.settling_band, self.steady_state_from = settling_band, steady_state_from
        self.boundary_layer = boundary_layer
        self.late_from = late_from
        self.steps = 0
        self._axes: dict[str, Any] = {}

    def start(self, layout: Layout) -> None:
        phi = self.boundary_layer
        if phi is None:
            phi = layout.switching.get("phi", math.nan)
        self._start(set(layout.names), phi)

    def _start(self, names: set[str], boundary_layer: float) -> None:
        track = (self.h, self.settling_band, self.steady_state_from)
        for axis in ("theta", "psi"):
            self._axes[axis] = {
                "true": AxisMetrics(*track), "measured": AxisMetrics(*track),
                "sliding": SlidingMetrics(self.h, boundary_layer),
                "oscillation": Oscillation(self.h, self.steady_state_from),
                "late": WindowMax(self.late_from),
                "angle": f"{axis}_true" if f"{axis}_true" in names else axis,
                "rate": (f"{axis}_dot", f"{axis}_dot_true")
                if {f"{axis}_dot", f"{axis}_dot_true"} <= names else None,
                "s": f"s_{axis}" if f"s_{axis}" in names else None}
        self._voltages = {v: VoltageMetrics(self.h, self.v_max, self.steady_state_from)
                          for v in ("Vp", "Vy")}

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        t = chunk["time"]
        for axis, tracked in self._axes.items():
            reference = chunk[f"{axis}_ref"]
            e = chunk[tracked["angle"]] - reference
            tracked["true"].add(t, e)
            tracked["oscillation"].add(t, e)
            tracked["late"].add(t, np.abs(e))
            tracked["measured"].add(t, chunk[axis] - reference)
            rate = tracked["rate"]
            tracked["sliding"].add(chunk[tracked["s"]] if tracked["s"] else None,
                                   chunk[rate[0]] - chunk[rate[1]] if rate else None)
        for name, tracker in self._voltages.items():
            tracker.add(t, chunk[name])
        self.steps += len(t)

    def close(self, status: str) -> None:
        pass

    def result(self) -> dict[str, dict[str, float]]:
        """:func:`run_metrics` of the steps added; empty with fewer than 2 steps."""
        if self.steps < 2:
            return {}
        metrics = {}
        for axis, tracked in self._axes.items():
            metrics[axis] = {**tracked["true"].result(), **tracked["sliding"].result(),
                             **tracked["oscillation"].result()}
            metrics[f"{axis}_measured"] = tracked["measured"].result()
        for name, tracker in self._voltages.items():
            metrics[name] = tracker.result()
        return metrics

    def late_error(self) -> dict[str, float]:
        """max |e| of the true angle for t >= ``late_from``, per axis (nan: none so late)."""
        return {axis: tracked["late"].value for axis, tracked in self._axes.items()}


def run_metrics(result: dict[str, np.ndarray], h: float, v_max: float,
                settling_band: float, steady_state_from: float,
                boundary_layer: float = math.nan) -> dict[str, dict[str, float]]:
    """All metrics of a run held in memory as columns (:class:`RunMetrics` fed at once)."""
    metrics = RunMetrics(h, v_max, settling_band, steady_state_from, boundary_layer)
    metrics._start(set(result), boundary_layer)
    if len(result["time"]):
        metrics.add(result)
    return metrics.result()


AXIS_METRICS = ("rmse", "iae", "ise", "itae", "max_abs_error", "steady_state_band",
                "settling_time", "overshoot", "steady_state_band_4s", "settling_time_100mrad")
SLIDING_METRICS = ("s_sign_changes_per_s", "boundary_layer_fraction", "rate_error_rms")
VOLTAGE_METRICS = ("peak_abs", "effort", "total_variation", "saturated_fraction",
                   "saturated_fraction_steady", "power_above_10hz")
METRIC_NAMES = tuple([f"{axis}.{m}" for axis in ("theta", "psi")
                      for m in (*AXIS_METRICS, *SLIDING_METRICS, *OSCILLATION_METRICS)]
                     + [f"{axis}_measured.{m}" for axis in ("theta", "psi") for m in AXIS_METRICS]
                     + [f"{volt}.{m}" for volt in ("Vp", "Vy") for m in VOLTAGE_METRICS])
"""Flat names of every metric of :func:`run_metrics` (``theta.iae``, ``Vp.peak_abs``...)."""


def flatten(metrics: dict[str, dict[str, float]]) -> dict[str, float]:
    """:func:`run_metrics` output as ``{"theta.iae": ..., ...}`` in :data:`METRIC_NAMES` order."""
    return {name: metrics[group][key]
            for name in METRIC_NAMES for group, key in [name.split(".", 1)]}
