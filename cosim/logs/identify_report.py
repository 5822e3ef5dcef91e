"""What ``identify`` writes: the identified parameter set (a TOML file every command takes as
a plant set), identify.json, and the table it prints."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cosim
from cosim.master.results_file import replace_atomically

from .format import Log
from .free import FREE, SENSOR_SET, START_SET
from .identify import Fit
from .parameter_file import write_parameter_set

QUANTISATION = 1 / math.sqrt(12)
"""The RMS, in counts, of an encoder's rounding alone (uniform over one count)."""


def fit_summary(fit: Fit, log: Log) -> dict[str, Any]:
    """identify.json's content."""
    return {
        "log": str(log.path), "samples": len(log.t), "duration_s": log.duration,
        "parameters": {n: {"value": fit.values[n], "standard_error": fit.standard_errors[n],
                           "unit": FREE[n].unit, "start": fit.start[n],
                           "bounds": _bounds(fit, n),
                           "most_correlated_with": {"name": fit.correlations[n][0],
                                                    "correlation": fit.correlations[n][1]}}
                       for n in fit.names},
        "residual_rms_counts": fit.residual_rms_counts,
        "quantisation_rms_counts": QUANTISATION,
        "segments": fit.segments, "sim_step_s": fit.sim_step, "evaluations": fit.evaluations,
        "message": fit.message, "notes": fit.notes, "start_set": START_SET,
        "sensors_from": SENSOR_SET}


def _bounds(fit: Fit, name: str) -> list[float]:
    """The range the fit kept ``name`` in: static friction's is from its Coulomb level up
    (the fit moves the excess Fs - Fc)."""
    if name.startswith("Fs_"):
        coulomb = getattr(fit.params, f"Fc_{name[3:]}")
        return [coulomb, coulomb + FREE[name].upper]
    return [FREE[name].lower, FREE[name].upper]


def write_fit(fit: Fit, log: Log, out: Path) -> tuple[Path, Path]:
    """identified.toml and identify.json in ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    residual = ", ".join(f"{a} {fit.residual_rms_counts[a]:.3g}" for a in ("theta", "psi"))
    header = [f"identified by python -m cosim identify {log.path} (ipbsmc-aero2 "
              f"{cosim.__version__}; docs/twin.md)",
              f"fitted: {', '.join(fit.names)}: output error on {fit.segments} segments of the "
              f"log ({log.duration:.4g} s), each from the log's state,",
              f"  simulated in steps of {fit.sim_step:g} s; residual RMS in encoder counts "
              f"{residual} (rounding alone: {QUANTISATION:.3g})",
              f"every other value is the {START_SET} set's; the encoders and rate channels are "
              f"the Aero 2's ({SENSOR_SET}), not fitted",
              *(f"note: {note}" for note in fit.notes)]
    notes = {}
    for name in fit.names:
        note = (f"fitted, standard error {fit.standard_errors[name]:.2g} {FREE[name].unit} "
                f"(start {fit.start[name]:g})")
        if name == "delay_command":
            note += "; the loop's whole transport delay, commands and measurements"
        notes[name] = note
    toml = write_parameter_set(out / "identified.toml", fit.params,
                               f"identified from {log.path.name}", header, notes)
    text = json.dumps(fit_summary(fit, log), indent=2, allow_nan=True) + "\n"
    report = replace_atomically(out / "identify.json", lambda handle: handle.write(text))
    return toml, report


def table(fit: Fit) -> str:
    """The fitted values with their standard errors, and the residual."""
    lines = [f"{'parameter':16s} {'value':>12s} {'std error':>10s} {'(%)':>6s} "
             f"{'start':>10s}  unit"]
    for n in fit.names:
        value, error = fit.values[n], fit.standard_errors[n]
        share = f"{100 * error / abs(value):.2g}" if value else "-"
        lines.append(f"{n:16s} {value:12.5g} {error:10.2g} {share:>6s} {fit.start[n]:10.4g}  "
                     f"{FREE[n].unit}")
    lines.append(f"residual RMS: theta {fit.residual_rms_counts['theta']:.3g}, psi "
                 f"{fit.residual_rms_counts['psi']:.3g} encoder counts (the rounding alone: "
                 f"{QUANTISATION:.3g}); {fit.segments} segments, {fit.evaluations} simulations")
    return "\n".join(lines)
