"""Run one scenario as a co-simulation of FMUs: the glue between scenario, system, slaves,
algorithm, observers and the recording's sinks. Nothing computed is lost: the sinks get
every step recorded up to a fault, then the status ``incomplete: <why>``; a caller that
streams the steps to disk (:class:`~cosim.master.results_file.ResultFile`) holds them there
as the run goes, and memory does not grow with the run unless the columns are kept."""
from __future__ import annotations

import gc
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cosim.exceptions import ConfigError, FMUError, RunInterrupted
from cosim.fmus.build import DEFAULT_FMU_DIR
from cosim.fmus.lookup import resolve_fmu
from cosim.hil.device import declares_device, is_device
from cosim.hil.options import HILOptions, check_hil_options
from cosim.hil.process import EmulatorProcess
from cosim.master.native.build import load_library, unavailable_reason
from cosim.master.native.loop import CHUNK
from cosim.scenarios.scenario import SIGNALS, Scenario

from .algorithms import ALGORITHMS
from .interrupts import DeferredInterrupts
from .observers import Progress, TimingRecorder
from .recording import (DEVICE_CHUNK, DEVICE_SWITCH_INTERVAL, ColumnStore, Recorder, Sink,
                        VoltageScale)
from .slave import FMUSlave, Slave
from .system import DEFAULT_SYSTEM, System, SystemSpec, load_system


SWITCHING = ("gamma_theta", "gamma_psi", "phi")
PASS_THROUGH = {"method": "rate_channels"}
"""The estimator that gives the plant's outputs as they are: a scenario that asks for it
runs on a system without an estimator too (the two-FMU system wires them so)."""
"""Controller parameters a run reports (:attr:`RunResult.switching`)."""


@dataclass
class RunResult:
    """What a run produced. ``complete`` is false when it stopped at ``error``."""

    scenario: Scenario
    columns: dict[str, np.ndarray] | None
    """Every recorded step by column name (``time`` first); None when the run was asked
    not to keep them (its sinks had them)."""
    units: dict[str, str | None]
    complete: bool
    steps_recorded: int = 0
    error: str | None = None
    wall_time: float = 0.0
    """s spent stepping (the sinks' time left out: :attr:`write_time`)."""
    write_time: float = 0.0
    """s the sinks took (writing results.csv, summing the metrics)."""
    disturbance_std: tuple[float, float] | None = None
    v_max: float = math.inf
    notes: list[str] = field(default_factory=list)
    hil: dict[str, Any] | None = None
    """The HIL report (:mod:`cosim.hil.report`) when the plant is a device in the loop."""
    loop: str = ""
    """The step loop that ran: ``native`` or ``python`` (:mod:`cosim.master.algorithms`)."""
    switching: dict[str, float] = field(default_factory=dict)
    """The controller's switching gains gamma_theta, gamma_psi (N*m) and boundary layer phi
    (rad/s), those it has: the metrics compare the disturbance and s with them."""

    @property
    def boundary_layer(self) -> float:
        """The controller's phi, rad/s (nan: it has none)."""
        return self.switching.get("phi", math.nan)

    @property
    def status(self) -> str:
        """``complete``, or ``incomplete: <why>``."""
        return "complete" if self.complete else f"incomplete: {self.error}"


def _apply_values(slave: Slave, defaults: dict[str, Any], overrides: dict[str, Any],
                  scenario: Scenario, table: str) -> None:
    for name in overrides:
        var = slave.variables.get(name)
        if var is None or var.causality not in ("parameter", "input"):
            raise ConfigError(f"{scenario.source_of(table, name)}: field '{table}.{name}': "
                              f"{slave.name} has no parameter {name!r}")
    slave.set_start_values({k: v for k, v in defaults.items()
                            if k in slave.variables and k not in overrides})
    for name, value in overrides.items():  # one by one: a value the FMU rejects is named
        try:
            slave.set_start_values({name: value})
        except FMUError as exc:
            raise ConfigError(f"{scenario.source_of(table, name)}: field '{table}.{name}': "
                              f"{exc}") from None


def disturbance_std(scenario: Scenario, spec: SystemSpec, fmu_dir: Path) -> tuple[float, float] | None:
    """Standard deviation (V) of the noise on (dVp, dVy): stated, or ``scale`` times the
    undisturbed voltage's statistic (:func:`fmu_src.noise.scale_base`).

    The calibration run is a simulation: with a device in the loop it runs on the
    simulated plant (``Aero2Plant``), never on the device.
    """
    d = scenario.disturbance
    if not d.enabled:
        return None
    if d.std is not None:
        return d.std
    calm = scenario.with_changes(disturbance=type(d)(enabled=False))
    if declares_device(resolve_fmu(spec.components[spec.plant], fmu_dir)):
        spec = replace(spec, components={**spec.components, spec.plant: "Aero2Plant"})
    voltages = VoltageScale()
    try:
        base = run_scenario(calm, spec, fmu_dir, progress=False, sinks=[voltages],
                            keep_columns=False)
    except RunInterrupted:  # its steps are the calibration's, not the run the user asked for
        raise KeyboardInterrupt("interrupted during the disturbance calibration") from None
    if not base.complete:
        raise FMUError(f"calibration run for the disturbance failed: {base.error}")
    scale_p, scale_y = voltages.scale(d.relative_to)
    return d.scale * scale_p, d.scale * scale_y


def run_scenario(scenario: Scenario, spec: SystemSpec | None = None,
                 fmu_dir: Path | str = DEFAULT_FMU_DIR, progress: bool = True,
                 algorithm: str | None = None, hil: HILOptions | None = None,
                 loop: str = "auto", sinks: Sequence[Sink] = (),
                 keep_columns: bool = True) -> RunResult:
    """Co-simulate ``scenario`` on the system ``spec`` (default: the paper's closed loop).

    ``loop`` picks the step loop (:data:`cosim.master.native.loop.LOOPS`); a device in the loop is
    always stepped by the Python loop, which records its timing after every step
    (``auto`` takes it; ``native`` is a ConfigError).

    When the plant is a device in the loop (``Aero2HIL``), ``hil`` says how to reach it
    (default :class:`HILOptions`); with the emulator backend and no address, an emulator
    process is started for the run and stopped after it.

    ``sinks`` get the run's steps as they are recorded (:mod:`cosim.master.recording`);
    ``keep_columns`` false leaves :attr:`RunResult.columns` None, so that memory does not
    grow with the run (the sinks had every step).

    Raises
    ------
    ConfigError
        For a bad system, scenario field or connection (before any step runs).
    FMUError
        If an FMU cannot be loaded or initialised. A failure *during* the run does not
        raise: the result comes back with ``complete = False`` and the error.
    RunInterrupted
        After Ctrl-C or SIGTERM, with the steps recorded until then (see :func:`simulate`).
    KeyboardInterrupt
        After Ctrl-C or SIGTERM during the disturbance calibration (nothing to write).
    """
    scenario.check_size()  # again: --step or code may have changed a checked scenario
    spec = spec or load_system(DEFAULT_SYSTEM)
    fmu_dir = Path(fmu_dir)
    algorithm_name = algorithm or scenario.algorithm
    if algorithm_name not in ALGORITHMS:
        raise ConfigError(f"algorithm {algorithm_name!r}: choose from {', '.join(ALGORITHMS)}")
    paths = {name: resolve_fmu(ref, fmu_dir) for name, ref in spec.components.items()}
    if loop == "native":  # said before anything runs, a device opens or a calibration steps
        if declares_device(paths[spec.plant]):
            raise ConfigError("--loop native: a device in the loop is stepped by the Python "
                              "loop (its timing is recorded after every step)")
        if load_library() is None:
            raise ConfigError(f"--loop native: the native step loop is unavailable: "
                              f"{unavailable_reason()} (use --loop python)")
    std = disturbance_std(scenario, spec, fmu_dir)
    hil = hil or HILOptions()
    if not declares_device(paths[spec.plant]):
        return _run_loaded(scenario, spec, paths, std, algorithm_name, progress, None, loop,
                           sinks, keep_columns)
    check_hil_options(hil)
    if hil.backend == "emulator" and not hil.address:
        # The emulator ticks at the loop's rate and at the slave's pace.
        pace = ("--rate", f"{1.0 / scenario.step:g}",
                "--speed", repr(float(scenario.plant_values.get("real_time_factor", 1.0))))
        with EmulatorProcess(hil.emulator_preset, hil.watchdog_timeout, pace) as emulator:
            device = hil.plant_values(emulator.address, emulator.token.hex())
            return _run_loaded(scenario, spec, paths, std, algorithm_name, progress, device, loop,
                               sinks, keep_columns)
    return _run_loaded(scenario, spec, paths, std, algorithm_name, progress,
                       hil.plant_values(hil.address), loop, sinks, keep_columns)


def _run_loaded(scenario: Scenario, spec: SystemSpec, paths: dict[str, Path],
                std: tuple[float, float] | None, algorithm_name: str, progress: bool,
                device_values: dict[str, Any] | None, loop: str, sinks: Sequence[Sink],
                keep_columns: bool) -> RunResult:
    slaves: dict[str, Slave] = {}
    # Loading (pythonfmu imports the slave's code) and freeing run Python inside FMU calls
    # too: the signals wait for the master's code from the first load to the last free.
    with DeferredInterrupts() as interrupts:
        try:
            for name, path in paths.items():
                slaves[name] = FMUSlave(path, name)
            system = System(spec, slaves, list(SIGNALS))
            result = simulate(scenario, system, std, algorithm_name, progress, device_values,
                              loop, interrupts, sinks, keep_columns)
        finally:
            terminate_all(slaves, spec.plant)
            for slave in slaves.values():
                slave.free()
    if interrupts.requested is not None:  # arrived after the steps: the run is whole, stop now
        raise RunInterrupted(result)
    return result


def terminate_all(slaves: dict[str, Slave], plant: str) -> None:
    """Terminate every slave, the plant first: a device in the loop gets 0 V before anything
    else happens."""
    if plant in slaves:  # absent when loading stopped before it
        slaves[plant].terminate()
    for slave in slaves.values():
        slave.terminate()


def simulate(scenario: Scenario, system: System, std: tuple[float, float] | None,
             algorithm_name: str, progress: bool = False,
             device_values: dict[str, Any] | None = None, loop: str = "auto",
             interrupts: DeferredInterrupts | None = None, sinks: Sequence[Sink] = (),
             keep_columns: bool = True) -> RunResult:
    """One run on instantiated (or reset) slaves: set the scenario's values, initialise,
    step, terminate. The slaves are left terminated, not freed: a study worker resets and
    reuses them for its next run.

    ``interrupts`` is the caller's :class:`~cosim.master.interrupts.DeferredInterrupts` if it holds
    one over a wider span (loading and freeing the slaves); else the run holds its own.
    ``sinks`` and ``keep_columns`` as in :func:`run_scenario`.

    Raises
    ------
    ConfigError, FMUError
        Before the first step, as :func:`run_scenario`.
    RunInterrupted
        After Ctrl-C or SIGTERM (:mod:`cosim.master.interrupts`): the slaves are terminated, and
        the exception carries the steps recorded until then, marked incomplete when the
        stepping was cut short.
    """
    if interrupts is None:
        with DeferredInterrupts() as own:
            result = simulate(scenario, system, std, algorithm_name, progress, device_values,
                              loop, own, sinks, keep_columns)
        if own.requested is not None:
            raise RunInterrupted(result)
        return result
    spec, slaves = system.spec, system.slaves
    signals = scenario.signal_rows(std)
    plant = slaves[spec.plant]
    bar = recorder = None
    recording = frozen = False  # the recorder's sinks are open; the heap is frozen
    interrupted = False
    switch_interval = sys.getswitchinterval()
    try:
        _apply_values(plant, scenario.plant_start_values(), scenario.plant_values, scenario, "plant")
        if device_values is not None:
            plant.set_start_values(device_values)
        controller = slaves[spec.controller]
        _apply_values(controller, scenario.controller_start_values(),
                      scenario.controller_values, scenario, "controller")
        if spec.estimator is not None:
            _apply_values(slaves[spec.estimator], scenario.estimator_start_values(),
                          scenario.estimator_values, scenario, "estimator")
        elif scenario.estimator_values and scenario.estimator_values != PASS_THROUGH:
            # Only the pass-through is what wiring the plant to the controller already does.
            raise ConfigError(f"{scenario.source}: table [estimator]: the system "
                              f"{spec.source} has no estimator component")
        system.initialize(0.0, scenario.duration, signals(0, 1)[0].tolist())
        switching = controller.get_values([n for n in SWITCHING if n in controller.variables])
        timing = TimingRecorder(plant) if is_device(plant) else None
        store = ColumnStore() if keep_columns else None
        recorder = Recorder(system, scenario.steps, 0.0, scenario.step,
                            [*sinks, *([store] if store is not None else [])], switching, timing,
                            chunk=CHUNK if timing is None else DEVICE_CHUNK,
                            background=timing is not None)
        recording = True
        if timing is not None:  # the sinks' thread gives the GIL back to the loop at once
            sys.setswitchinterval(DEVICE_SWITCH_INTERVAL)
            # No collection during the real-time run may walk the host's whole heap (in a
            # long-lived process, a notebook or a test session, one takes 100 ms or more).
            gc.freeze()
            frozen = True
        algorithm = ALGORITHMS[algorithm_name](loop)
        if loop != "python":
            load_library()  # a first compile is not part of the run's time
        bar = Progress(scenario.steps, scenario.name, enabled=progress)

        def observe(k: int, t: float) -> None:
            if timing is not None:
                timing(k, t)
            bar(k, t)
            interrupts.check()  # here, in the master's code, not inside an FMU

        start = time.perf_counter()
        error = None
        try:
            interrupts.check()  # a Ctrl-C during set-up: no step at all (a device stays at 0 V)
            algorithm.run(system, 0.0, scenario.step, scenario.steps, signals, observe, recorder)
        except FMUError as exc:
            error = str(exc)
        except KeyboardInterrupt:
            interrupted = True
            error = f"interrupted by the user at t = {recorder.steps_done * scenario.step:.6g} s"
        except OSError as exc:  # a sink could not write (a full disk): stop, keep what is written
            error = f"the results could not be written: {exc}"
        wall = time.perf_counter() - start - recorder.sink_seconds
        # Terminate before anything else: a device in the loop gets 0 V now, not after the
        # results are assembled (FMI 2.0 lets the final values be read after terminate).
        terminate_all(slaves, spec.plant)
        status = "complete" if error is None else f"incomplete: {error}"
        try:
            recorder.close(status)
        except OSError as exc:
            error = error or f"the results could not be written: {exc}"
        finally:
            recording = False
        result = RunResult(scenario, store.columns if store is not None else None,
                           recorder.units, complete=error is None, error=error,
                           steps_recorded=recorder.steps_done, wall_time=wall,
                           write_time=recorder.sink_seconds,
                           disturbance_std=std, v_max=scenario.plant_parameters().V_max,
                           hil=timing.report(scenario.step) if timing is not None else None,
                           loop=algorithm.used_loop, switching=switching)
    except BaseException as exc:  # the sinks still hear how the run ended, and let go
        if recording:
            recorder.abort(f"incomplete: {exc or type(exc).__name__}")
        raise
    finally:
        sys.setswitchinterval(switch_interval)
        if frozen:
            gc.unfreeze()
        if bar is not None:
            bar.close()
        terminate_all(slaves, spec.plant)
    if interrupted:
        raise RunInterrupted(result)
    return result
