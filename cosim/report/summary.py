"""Write a run's files (results.csv, metrics.json, hil_report.json, plots) as it goes, and
compare with the paper."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cosim.hil.report import hil_report_json
from cosim.master.recording import Layout
from cosim.master.results_file import ResultFile, replace_atomically
from cosim.master.runner import RunResult
from cosim.scenarios.scenario import Scenario

from fmu_src.noise import lag_std_ratio

from .metrics import RunMetrics
from .plot_points import PlotPoints
from .plot_worker import PlotWorker, draw_here, figures_of

PAPER = {
    # Section 4 of the paper, as reported (simulation).
    "undisturbed": {"settling_time": 2.0, "steady_state_band": 0.05, "Vp_peak": 5.2, "Vy_peak": 6.0},
    "disturbed": {"steady_state_band": 0.08, "error_after_15s": 0.12, "transient_peak": 0.35,
                  "Vp_peak": 7.5, "Vy_peak": 7.5},
}


def disturbance_report(result: RunResult) -> dict[str, Any] | None:
    """The disturbance against what the controller's switching term can reject.

    Per axis: the noise std on each motor (V), the torque std it causes on the plant
    (N*m: the noise passes the rotors' lag first, which with the 0.1 s hold and 0.165 s lag
    of aero2_hifi halves it, :func:`fmu_src.noise.lag_std_ratio`; then the plant's
    D_t Lambda, the motors' noises independent), the controller's gamma (N*m) and their
    ratio, and gamma's voltage equivalent gamma / (D_t K_axis,axis) (V): the front-motor
    voltage whose torque is gamma on pitch, the rear one's on yaw. The switching term
    rejects a matched torque disturbance that stays below gamma.
    """
    if result.disturbance_std is None:
        return None
    s = result.scenario
    p = s.plant_parameters()
    lag = lag_std_ratio(s.disturbance.sample_time, p.tau_rotor)
    std_p, std_y = result.disturbance_std
    torque_std = {"theta": lag * p.D_t * math.hypot(p.Kpp * std_p, p.Kpy * std_y),
                  "psi": lag * p.D_t * math.hypot(p.Kyp * std_p, p.Kyy * std_y)}
    own_gain = {"theta": p.D_t * p.Kpp, "psi": p.D_t * p.Kyy}
    axes = {}
    for axis in ("theta", "psi"):
        gamma = result.switching.get(f"gamma_{axis}", math.nan)
        axes[axis] = {"torque_std_Nm": torque_std[axis], "gamma_Nm": gamma,
                      "torque_std_over_gamma": torque_std[axis] / gamma if gamma > 0 else math.nan,
                      "gamma_voltage_equivalent_V": gamma / own_gain[axis]}
    d = s.disturbance
    return {"std_V": [std_p, std_y],
            "given_as": "std" if d.std is not None else f"{d.scale:g} x {d.relative_to}",
            "rotor_lag_std_ratio": lag,
            "calibrated_on": d.calibrated_on if d.std is not None else s.controller_for,
            **axes}


def summarize(result: RunResult, metrics: RunMetrics) -> dict[str, Any]:
    """metrics.json content: status, scenario settings and every metric (``metrics``: the
    run's steps, summed)."""
    s = result.scenario
    steps = result.steps_recorded
    return {
        "scenario": s.name,
        "status": result.status,
        "complete": result.complete,
        "error": result.error,
        "steps_recorded": int(steps),
        "step": s.step,
        "duration": s.duration,
        "parameter_set": s.plant_set,
        "controller_parameter_set": s.controller_set,
        "controller_values": s.controller_values,
        "plant_values": s.plant_values,
        "V_max": result.v_max if math.isfinite(result.v_max) else "inf",
        "disturbance_std_V": list(result.disturbance_std) if result.disturbance_std else None,
        "disturbance": disturbance_report(result),
        "wall_time_s": result.wall_time,
        "write_time_s": result.write_time,
        "step_loop": result.loop,
        "real_time_factor": (s.step * steps / result.wall_time) if result.wall_time > 0 else None,
        "settling_band_rad": s.metrics.settling_band,
        "steady_state_from_s": s.metrics.steady_state_from,
        "max_abs_error_after_15s": metrics.late_error(),
        "metrics": metrics.result(),
        "notes": result.notes,
        "hil": result.hil,
    }


UNDEFINED_REASONS = (
    ("_4s", "the run ends before 4 s"),
    ("steady", "no steady window in the run: it ends before steady_state_from_s"),
    ("oscillation", "no steady window in the run: it ends before steady_state_from_s"),
    ("settling_time", "the error does not settle into the band before the run ends"),
    ("after_15s", "the run ends before 15 s"),
)
"""Why a figure a run cannot give is undefined, by a part of its name (the first that
matches); any other: 'not defined for this run'."""


def json_ready(summary: dict[str, Any]) -> dict[str, Any]:
    """``summary`` as strict JSON: each non-finite number (a figure the run cannot give)
    becomes null, and ``undefined`` maps its dotted name to the reason (NaN is not JSON)."""
    undefined: dict[str, str] = {}

    def clean(value: Any, name: str) -> Any:
        if isinstance(value, dict):
            return {k: clean(v, f"{name}.{k}" if name else str(k)) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v, f"{name}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, float) and not math.isfinite(value):
            undefined[name] = next((why for part, why in UNDEFINED_REASONS if part in name),
                                   "not defined for this run")
            return None
        return value

    data = clean(summary, "")
    data["undefined"] = undefined
    return data


HIL_REPORT_EVERY = 2.0
"""s of a device run between two refreshes of its hil_report.json (marked incomplete until
the run ends), so that a killed HIL run leaves its timing and counters so far."""


class RunFiles:
    """The sinks that write a run's folder while it steps (:mod:`cosim.master.recording`):
    results.csv streamed (:class:`~cosim.master.results_file.ResultFile`), the metrics
    summed, the plots' points kept, and for a device in the loop hil_report.json refreshed
    every :data:`HIL_REPORT_EVERY` s. :meth:`finish` writes the rest once the run is over.
    Enter :class:`~cosim.report.run_folder.RunFolder` first.
    """

    def __init__(self, out_dir: Path, scenario: Scenario, plots: bool = True,
                 plotter: PlotWorker | None = None) -> None:
        self.out_dir = out_dir
        self.plotter = plotter
        self.results = ResultFile(out_dir / "results.csv")
        self.metrics = RunMetrics(scenario.step, scenario.plant_parameters().V_max,
                                  scenario.metrics.settling_band, scenario.metrics.steady_state_from)
        self.points = PlotPoints() if plots else None
        self.hil_report = _HILReportRefresh(out_dir / "hil_report.json",
                                            max(1, round(HIL_REPORT_EVERY / scenario.step)))

    @property
    def sinks(self) -> list:
        """Pass to :func:`cosim.master.runner.run_scenario` as ``sinks``."""
        return [self.results, self.metrics, self.hil_report,
                *([self.points] if self.points is not None else [])]

    def finish(self, result: RunResult, plots: bool = True,
               lyapunov: bool = False) -> dict[str, Any]:
        """metrics.json, the final hil_report.json and (with ``plots``) the PNG plots, each
        put in place whole, lyapunov.png too with ``lyapunov`` (when the controller reports
        its Lyapunov function); returns the summary. With a plot worker the figures are
        drawn there while this process writes the rest."""
        jobs = []
        if plots and self.points is not None and result.steps_recorded > 1:
            figures = figures_of(self.points, result.disturbance_std is not None, lyapunov)
            jobs = [(figure, self.out_dir / f"{figure}.png") for figure in figures]
            if self.plotter is not None:
                self.plotter.submit(result.scenario.name, self.points, jobs)
        try:
            summary = summarize(result, self.metrics)
            text = json.dumps(json_ready(summary), indent=2, allow_nan=False) + "\n"
            replace_atomically(self.out_dir / "metrics.json", lambda handle: handle.write(text))
            if result.hil is not None:
                report = hil_report_json({"status": result.status, **result.hil})
                replace_atomically(self.out_dir / "hil_report.json",
                                   lambda handle: handle.write(report))
        finally:  # the worker's answer is this run's, whatever happened here
            if jobs and self.plotter is not None:
                self.plotter.wait()
        if jobs and self.plotter is None:
            draw_here(result.scenario.name, self.points, jobs)
        return summary


class _HILReportRefresh:
    """Sink: hil_report.json every ``every`` steps of a device run, marked incomplete.

    It runs on the loop's thread (the report reads the device's counters, an FMI call) and
    hands the writing to the recording's thread, after the rows it counts."""

    on_loop_thread = True

    def __init__(self, path: Path, every: int) -> None:
        self.path, self.every = path, every
        self.timing = None
        self.step = 0.0
        self.steps = self.refreshed = 0
        self._jobs = None

    def start(self, layout: Layout) -> None:
        self.timing, self.step, self._jobs = layout.device_timing, layout.h, layout.jobs

    def add(self, chunk: dict[str, Any]) -> None:
        self.steps += len(chunk["time"])
        if self.timing is not None and self._jobs is not None and self.steps - self.refreshed >= self.every:
            self.refreshed = self.steps
            report = hil_report_json({"status": "incomplete: the run is still going (or was "
                                                "killed): the figures so far",
                                      **self.timing.report(self.step)})
            # Written by the recording's thread, and not pushed to disk each time: the loop
            # is real time (the report the run ends with is).
            self._jobs.submit(lambda: replace_atomically(
                self.path, lambda handle: handle.write(report), durable=False))

    def close(self, status: str) -> None:
        pass


def _fmt(value: Any, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value:.3g}{unit}"


def comparison_table(summaries: dict[str, dict[str, Any]]) -> str:
    """A plain-text table of the reproduced figures beside the paper's."""
    rows = [("figure", "this run", "paper")]
    for name, summary in summaries.items():
        m = summary.get("metrics") or {}
        if not m:
            continue
        paper = PAPER.get(name, {})
        th, ps = m["theta"], m["psi"]
        rows.append((f"[{name}]", "", ""))
        rows.append(("settling time theta / psi (s)",
                     f"{_fmt(th['settling_time'])} / {_fmt(ps['settling_time'])}",
                     _fmt(paper.get("settling_time"), " (both)") if "settling_time" in paper else "-"))
        rows.append((f"steady-state |e| theta / psi (rad, t >= {summary['steady_state_from_s']:g} s)",
                     f"{_fmt(th['steady_state_band'])} / {_fmt(ps['steady_state_band'])}",
                     f"< {paper['steady_state_band']}" if "steady_state_band" in paper else "-"))
        if name == "disturbed":
            a15 = summary["max_abs_error_after_15s"]
            rows.append(("max |e| after 15 s theta / psi (rad)",
                         f"{_fmt(a15['theta'])} / {_fmt(a15['psi'])}", f"{paper['error_after_15s']}"))
            rows.append(("max |e| theta / psi (rad)",
                         f"{_fmt(th['max_abs_error'])} / {_fmt(ps['max_abs_error'])}",
                         f"{paper['transient_peak']} (transient)"))
        else:
            rows.append(("max |e| theta / psi (rad)",
                         f"{_fmt(th['max_abs_error'])} / {_fmt(ps['max_abs_error'])}", "-"))
        rows.append(("peak |Vp| / |Vy| (V)", f"{_fmt(m['Vp']['peak_abs'])} / {_fmt(m['Vy']['peak_abs'])}",
                     f"{paper['Vp_peak']} / {paper['Vy_peak']}" if paper else "-"))
        rows.append(("total variation Vp / Vy (V)",
                     f"{_fmt(m['Vp']['total_variation'])} / {_fmt(m['Vy']['total_variation'])}", "-"))
        rows.append(("saturated fraction Vp / Vy",
                     f"{_fmt(m['Vp']['saturated_fraction'])} / {_fmt(m['Vy']['saturated_fraction'])}", "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
