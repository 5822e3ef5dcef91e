"""``python -m cosim replay LOG``: the twin against a log.

Open loop, the twin (:mod:`cosim.logs.twin`) is driven by the log's voltages from the log's
initial state, and its encoders are compared with the log's: RMS and largest difference
per axis, and the difference's spectrum. The yaw is an integrator with friction, so a free
open-loop run drifts from the recording by errors that add up; the same run restarted from
the log's state every :data:`RESTART_EVERY` seconds shows the model's error over that
horizon instead. Closed loop, the log's scenario and controller are co-simulated with the
twin as the plant (:func:`cosim.master.runner.run_scenario`) and the twin's angles and
voltages compared with the unit's: a log the project wrote carries its scenario, a lab's
needs ``--scenario`` (and ``--gains``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cosim.exceptions import ConfigError
from cosim.master.results_file import replace_atomically
from cosim.master.runner import disturbance_std, run_scenario
from cosim.master.system import DEFAULT_SYSTEM, SystemSpec, load_system
from cosim.scenarios.scenario import Scenario, apply_gains, load_scenario
from fmu_src.device.backend import PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV
from fmu_src.parameters import PlantParameters, load_parameter_set

from .format import Log, write_log
from .parameter_file import write_parameter_set
from .provenance import RunRecord
from .sink import log_sources, motor_voltages
from .twin import local_states, sample_interval, simulate

DEFAULT_TWIN = "aero2_hifi"
"""The twin of a log that does not carry its plant (a lab's): the project's model of a unit."""
RESTART_EVERY = 2.0
"""s between the restarts of the restarted open-loop run."""
BANDS = ((0.0, 0.1), (0.1, 1.0), (1.0, 10.0), (10.0, math.inf))
"""Hz: the bands whose share of the difference's RMS is reported."""
INITIAL = ("theta_0", "psi_0", "theta_dot_0", "psi_dot_0")
AXES = ("theta", "psi")


@dataclass
class Comparison:
    """Recorded against simulated angles of one replay."""

    t: np.ndarray
    recorded: np.ndarray
    """(n, 2): theta, psi, rad."""
    simulated: np.ndarray
    figures: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per axis: rms_rad, max_rad, max_at_s, rms_counts, band_rms_rad."""
    spectrum: tuple[np.ndarray, np.ndarray] | None = None
    """(frequency Hz, (m, 2) amplitude spectral density of the difference, rad/sqrt(Hz))."""


def compare(t: np.ndarray, recorded: np.ndarray, simulated: np.ndarray,
            counts: tuple[int, int]) -> Comparison:
    """The figures of simulated against recorded angles (rad; ``counts`` per revolution of
    the encoders for the RMS in counts, 0: none given)."""
    difference = simulated - recorded
    result = Comparison(t, recorded, simulated)
    h = sample_interval(t)
    if h is None:  # Welch wants a uniform grid: the difference on the median step's
        h = float(np.median(np.diff(t)))
        grid = np.arange(t[0], t[-1], h)
        uniform = np.column_stack([np.interp(grid, t, difference[:, i]) for i in range(2)])
    else:
        uniform = difference
    segment = min(len(uniform), 2 ** int(math.log2(max(8.0, 20.0 / h))))  # about 20 s
    from scipy.signal import welch  # here: scipy.signal takes 1 s to import, --help would pay it

    frequency, density = welch(uniform, fs=1.0 / h, nperseg=segment, axis=0, detrend=False)
    result.spectrum = (frequency, np.sqrt(density))
    df = frequency[1] - frequency[0] if len(frequency) > 1 else 1.0
    for i, axis in enumerate(AXES):
        d = difference[:, i]
        worst = int(np.argmax(np.abs(d)))
        bands = {}
        for lo, hi in BANDS:
            inside = (frequency >= lo) & (frequency < hi)
            bands[f"{lo:g}-{hi:g} Hz"] = float(np.sqrt(np.sum(density[inside, i]) * df))
        rms = float(np.sqrt(np.mean(d ** 2)))
        result.figures[axis] = {
            "rms_rad": rms, "max_rad": float(abs(d[worst])), "max_at_s": float(t[worst]),
            "rms_counts": rms * counts[i] / (2 * math.pi) if counts[i] else None,
            "band_rms_rad": bands}
    return result


def twin_of(record: RunRecord | None, plant_set: str | None) -> tuple[PlantParameters, str]:
    """The twin's parameters and what they are: ``--plant-set`` (a shipped name or a path),
    else the plant of a log the project simulated, else :data:`DEFAULT_TWIN`."""
    if plant_set is not None:
        return load_parameter_set(plant_set), plant_set
    if record is not None and record.plant is not None:
        return record.plant, f"the log's own plant ({record.scenario.plant_set})"
    return load_parameter_set(DEFAULT_TWIN), DEFAULT_TWIN


def start_of(log: Log, record: RunRecord | None) -> tuple[float, float, float, float]:
    """The state the twin starts from: a run's own initial state when the log carries it
    (exact; the log's first reading is quantised), else the log's first reading, with its
    first rate-channel readings when it has them (a unit at rest reads 0) or else the rates
    of a local fit (:func:`~cosim.logs.twin.local_states`)."""
    if record is not None:
        return tuple(float(record.scenario.plant_values.get(k, 0.0)) for k in INITIAL)
    if log.has("theta_dot") and log.has("psi_dot"):
        rates = (log["theta_dot"][0], log["psi_dot"][0])
    else:
        rates = local_states(log.t, log["theta"], log["psi"], [0])[0, 2:]
    return float(log["theta"][0]), float(log["psi"][0]), float(rates[0]), float(rates[1])


def open_loop(log: Log, params: PlantParameters, start: tuple[float, ...],
              restart_every: float) -> tuple[np.ndarray, np.ndarray]:
    """The twin's readings (n, 4) driven by the log's voltages: free from ``start``, and
    restarted from the log's smoothed state every ``restart_every`` s."""
    step = sample_interval(log.t)
    free = simulate(params, log.t, log["Vp"], log["Vy"], start, step=step)
    marks = np.arange(log.t[0] + restart_every, log.t[-1], restart_every)
    indices = sorted(set(np.searchsorted(log.t, marks).tolist()) - {0})
    states = local_states(log.t, log["theta"], log["psi"], indices)
    restarted = simulate(params, log.t, log["Vp"], log["Vy"], start,
                         dict(zip(indices, states.tolist())), step=step)
    return free, restarted


@dataclass
class ClosedLoop:
    """The twin in the log's loop."""

    scenario: Scenario
    controller: str
    columns: dict[str, np.ndarray]
    """t, Vp, Vy, theta, psi of the twin's run (the log's columns)."""


def loop_of(log: Log, record: RunRecord | None, scenario: str | None, gains: Path | None,
            controller: str | None) -> tuple[Scenario, SystemSpec, Scenario | None] | None:
    """The scenario and system of the log's loop (and the scenario as it ran, for its
    disturbance's calibration), or None when the log does not say and no ``--scenario`` was
    given."""
    if scenario is None and record is None:
        return None
    if scenario is not None:
        base = load_scenario(scenario)
        spec = load_system(DEFAULT_SYSTEM) if record is None else record.spec
        original = None
    else:
        base, spec, original = record.scenario, record.spec, record.scenario
    if controller is not None:
        spec.replace_fmu("controller", controller)
        base = base.for_controller(controller)
    if gains is not None:
        base = apply_gains(base, gains)
    return base, spec, original


def closed_loop(log: Log, record: RunRecord | None, twin_file: Path, start: tuple[float, ...],
                fmu_dir: Path, scenario: str | None = None, gains: Path | None = None,
                controller: str | None = None) -> ClosedLoop | None:
    """Co-simulate the log's loop with the twin (the parameter set ``twin_file``) as the
    plant, from ``start``, for as long as the log; None when the loop is unknown.

    Raises
    ------
    ConfigError
        If the log's sample time is not the scenario's step, or its references are not
        the scenario's.
    """
    loop = loop_of(log, record, scenario, gains, controller)
    if loop is None:
        return None
    base, spec, original = loop
    h = sample_interval(log.t)
    if h is None or abs(h - base.step) > 1e-9 * base.step:
        raise ConfigError(f"{log.path}: its sample time ({log.step:g} s) is not the scenario "
                          f"{base.name}'s step ({base.step:g} s): the closed loop cannot be "
                          f"replayed on the log's samples")
    _check_references(log, base)
    d = base.disturbance
    if d.enabled and d.std is None:  # the calibration the run made, on its own plant
        calibration = original or base
        plant_spec = replace(spec, components={**spec.components, spec.plant: "Aero2Plant"})
        d = replace(d, std=disturbance_std(calibration, plant_spec, fmu_dir))
    twin_spec = replace(spec, components={**spec.components, spec.plant: "Aero2Plant"})
    twin = base.with_changes(plant_set=str(twin_file.resolve()),
                             plant_values=dict(zip(INITIAL, start)), disturbance=d,
                             duration=len(log.t) * base.step)
    result = run_scenario(twin, twin_spec, fmu_dir, progress=False)
    if not result.complete:
        raise ConfigError(f"the twin's closed-loop run stopped: {result.error}")
    sources = log_sources(result.columns.keys(), twin_spec)
    v_max = twin.plant_parameters().V_max
    columns = {"t": result.columns["time"],
               **motor_voltages(result.columns, sources, v_max, device=False),
               **{a: result.columns[sources[a]] for a in AXES}}
    return ClosedLoop(twin, twin_spec.components[twin_spec.controller], columns)


def _check_references(log: Log, scenario: Scenario) -> None:
    for axis, reference in (("theta", scenario.reference_theta), ("psi", scenario.reference_psi)):
        if not log.has(f"{axis}_ref"):
            continue
        # On the scenario's clock, which starts with the log's first sample.
        wanted = np.array(reference.evaluate_many((log.t - log.t[0]).tolist())[0])
        gap = np.abs(wanted - log[f"{axis}_ref"])
        worst = int(np.argmax(gap))
        if gap[worst] > 1e-6:
            raise ConfigError(f"{log.path}: the scenario {scenario.name}'s {axis} reference is not "
                              f"the log's: {gap[worst]:.3g} rad apart at t = {log.t[worst]:g} s "
                              f"(give --scenario the scenario the log was recorded with)")


def replay(log: Log, record: RunRecord | None, params: PlantParameters, label: str, out: Path,
           fmu_dir: Path, restart_every: float = RESTART_EVERY, scenario: str | None = None,
           gains: Path | None = None, controller: str | None = None,
           plots: bool = True) -> dict[str, Any]:
    """Replay ``log`` on the twin ``params`` (``label`` says what it is), open and closed
    loop, and write into ``out``: replay.json (the summary returned), twin.toml (the twin
    as a parameter set), twin_open_loop.csv and twin_closed_loop.csv (the twin's runs as
    logs), and with ``plots`` replay_open_loop.png, replay_spectrum.png and
    replay_closed_loop.png."""
    out.mkdir(parents=True, exist_ok=True)
    twin_file = write_parameter_set(out / "twin.toml", params, f"the twin of the replay of "
                                    f"{log.path.name}: {label}",
                                    [f"written by python -m cosim replay {log.path}"])
    start = start_of(log, record)
    counts = (params.counts_pitch or PITCH_COUNTS_PER_REV, params.counts_yaw or YAW_COUNTS_PER_REV)
    recorded = np.column_stack([log["theta"], log["psi"]])
    free, restarted = open_loop(log, params, start, restart_every)
    runs = {"open_loop": compare(log.t, recorded, free[:, :2], counts),
            "open_loop_restarted": compare(log.t, recorded, restarted[:, :2], counts)}
    write_log(out / "twin_open_loop.csv",
              {"t": log.t, "Vp": log["Vp"], "Vy": log["Vy"], "theta": free[:, 0],
               "psi": free[:, 1], "theta_dot": free[:, 2], "psi_dot": free[:, 3]},
              [f"the twin ({label}) driven open loop by the voltages of {log.path}"])
    loop = closed_loop(log, record, twin_file, start, fmu_dir, scenario, gains, controller)
    summary: dict[str, Any] = {
        "log": str(log.path), "twin": label, "samples": len(log.t), "duration_s": log.duration,
        "start": dict(zip(INITIAL, start)), "restart_every_s": restart_every,
        "encoder_counts": list(counts), "closed_loop": None}
    if loop is not None:
        n = min(len(log.t), len(loop.columns["t"]))
        twin_angles = np.column_stack([loop.columns[a][:n] for a in AXES])
        runs["closed_loop"] = compare(log.t[:n], recorded[:n], twin_angles, counts)
        summary["closed_loop"] = {
            "scenario": loop.scenario.name, "controller": loop.controller,
            "voltage_rms_difference_V": {
                v: float(np.sqrt(np.mean((loop.columns[v][:n] - log[v][:n]) ** 2)))
                for v in ("Vp", "Vy")}}
        write_log(out / "twin_closed_loop.csv", {k: v[:n] for k, v in loop.columns.items()},
                  [f"the twin ({label}) in the closed loop of {log.path}: scenario "
                   f"{loop.scenario.name}, controller {loop.controller}"])
    summary["runs"] = {name: c.figures for name, c in runs.items()}
    text = json.dumps(summary, indent=2, allow_nan=True) + "\n"
    replace_atomically(out / "replay.json", lambda handle: handle.write(text))
    if plots:
        from .replay_plots import plot_replay

        plot_replay(runs, loop, log, out, label)
    return summary
