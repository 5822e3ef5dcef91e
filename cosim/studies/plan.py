"""From a study to runs: parameter names checked against the FMUs' model descriptions,
nominal values, and the scenario (and noise level) of each run.

The noise level is fixed for the whole study: with ``disturbance.std`` unset it is
``scale`` x the RMS voltage of the *nominal* scenario run undisturbed (one calibration run
before the study), so every run of a robustness study sees the same noise, whatever its
plant parameters. ``disturbance.scale`` as a study parameter scales that level.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError, FMUError
from cosim.master.choices import choices_of
from cosim.master.slave import typed_value
from cosim.master.system import SystemSpec
from cosim.report.metrics import METRIC_NAMES
from cosim.report.oscillation import BAND
from cosim.scenarios.scenario import Scenario


SAMPLE_TIME = "scenario.step"
"""The study parameter that sets the loop's communication step (s): the controller's and
the estimator's sample time."""
MIN_STEADY_WINDOW = 2.0 / BAND[1]
"""s: the shortest steady window a margin study's run may record, two periods of the fastest
oscillation its limit cycle rule looks for (a window under 2 / 0.2 Hz = 10 s sees
oscillations from 2 / its length only: :mod:`cosim.report.oscillation`)."""


@dataclass(frozen=True)
class Target:
    """Where a study parameter goes: ``role`` is ``plant``, ``controller``, ``estimator``,
    ``disturbance`` or ``scenario`` (its ``step``, the sample time of the loop)."""

    name: str
    role: str
    variable: str
    type: str
    start: Any
    choices: tuple[str, ...] = ()
    """A choice parameter's option names (codes 1, 2, ...: :mod:`cosim.master.choices`)."""
    source: Path | None = None
    """The file that varies it: what an error about a run's value of it names."""


def check_names(names: list[str], plot_metrics: tuple[str, ...], spec: SystemSpec,
                fmu_paths: dict[str, Path], source: Path, scenario: Scenario) -> dict[str, Target]:
    """Resolve every parameter name; a name the FMUs do not have, or one that would change
    nothing, is a :class:`ConfigError` naming the file, the key and why."""
    from fmpy import read_model_description

    parameters = {}
    for role in _roles(spec):
        component = getattr(spec, role)
        md = read_model_description(str(fmu_paths[component]), validate=False)
        entry = (role, {v.name: v for v in md.modelVariables if v.causality == "parameter"},
                 f"{component} ({md.coSimulation.modelIdentifier}.fmu)",
                 choices_of(fmu_paths[component]))
        # A parameter is named after its component or after the FMU in it (PID.kp_theta
        # when the controller component runs PID.fmu).
        parameters[component] = entry
        parameters.setdefault(md.coSimulation.modelIdentifier, entry)
    targets = {}
    for name in names:
        if name in ("disturbance.seed", "disturbance.scale"):
            if not scenario.disturbance.enabled:
                raise ConfigError(f"{source}: parameter {name!r}: scenario {scenario.name!r} "
                                  f"has no disturbance (its [disturbance] is not enabled)")
            if name == "disturbance.scale" and scenario.disturbance.std is not None:
                raise ConfigError(f"{source}: parameter {name!r}: scenario {scenario.name!r} "
                                  f"gives the noise std directly, so scale changes nothing")
            targets[name] = Target(name, "disturbance", name.split(".")[1],
                                   "Integer" if name.endswith("seed") else "Real", None)
            continue
        if name == SAMPLE_TIME:
            targets[name] = Target(name, "scenario", "step", "Real", None)
            continue
        component, _, variable = name.partition(".")
        if component not in parameters:
            allowed = ", ".join([*parameters, "disturbance", SAMPLE_TIME])
            raise ConfigError(f"{source}: parameter {name!r}: unknown component {component!r} "
                              f"(use {allowed})")
        role, variables, fmu, choices = parameters[component]
        var = variables.get(variable)
        if var is None:
            raise ConfigError(f"{source}: parameter {name!r}: {fmu} has no parameter "
                              f"{variable!r}{_nearest(variable, variables)}")
        if var.type not in ("Real", "Integer", "Boolean"):
            raise ConfigError(f"{source}: parameter {name!r} is a {var.type}: only numbers vary")
        targets[name] = Target(name, role, variable, var.type, var.start,
                               choices.get(variable, ()), source)
    for metric in plot_metrics:
        if metric not in METRIC_NAMES:
            raise ConfigError(f"{source}: plot metric {metric!r} unknown (e.g. {METRIC_NAMES[1]})")
    return targets


def check_scenario_values(scenario: Scenario, spec: SystemSpec, fmu_paths: dict[str, Path]) -> None:
    """The scenario's ``[plant]``, ``[controller]`` and ``[estimator]`` keys must be
    parameters of the FMUs, each value of its variable's type: checked once before a study
    or a run (nothing is written before), not found wrong by every run. An error names the
    file that set the value (a gains file, for its values)."""
    from fmpy import read_model_description

    for role in _roles(spec):
        values = _table(scenario, role)
        component = getattr(spec, role)
        md = read_model_description(str(fmu_paths[component]), validate=False)
        known = {v.name: v for v in md.modelVariables if v.causality in ("parameter", "input")}
        choices = choices_of(fmu_paths[component])
        for name, value in values.items():
            where = f"{scenario.source_of(role, name)}: field '{role}.{name}'"
            if name not in known:
                raise ConfigError(f"{where}: {component} ({fmu_paths[component].name}) has no "
                                  f"parameter {name!r}{_nearest(name, known)}")
            try:
                typed_value(f"{component}.{name}", known[name].type, value,
                            choices.get(name, ()))
            except FMUError as exc:
                raise ConfigError(f"{where}: {exc}") from None


def _nearest(name: str, names) -> str:
    """`` (did you mean 'x'?)`` for the nearest of ``names``, or nothing."""
    import difflib

    nearest = difflib.get_close_matches(name, list(names), 1)
    return f" (did you mean {nearest[0]!r}?)" if nearest else ""


def _roles(spec: SystemSpec) -> tuple[str, ...]:
    return ("plant", "controller") + (("estimator",) if spec.estimator is not None else ())


def _table(scenario: Scenario, role: str) -> dict[str, Any]:
    """The scenario's own values for the component of ``role`` (``[plant]``, ...)."""
    return getattr(scenario, f"{role}_values")


def nominal_values(scenario: Scenario, targets: dict[str, Target]) -> dict[str, float]:
    """The value each parameter has in the scenario (or its FMU start value)."""
    tables = {"plant": scenario.plant_start_values(),
              "controller": scenario.controller_start_values(),
              "estimator": scenario.estimator_start_values()}
    values = {}
    for name, t in targets.items():
        if t.role == "disturbance":
            values[name] = float(getattr(scenario.disturbance, t.variable))
        elif t.role == "scenario":
            values[name] = float(scenario.step)
        else:
            values[name] = _number(tables[t.role].get(t.variable, t.start), t.type, t.choices)
    return values


def _number(value: Any, kind: str, choices: tuple[str, ...] = ()) -> float:
    # Start values from a model description are strings ("false", "0.0232"); a scenario
    # names a choice ("levant"), whose code is the number.
    if value is None:
        return float("nan")
    if choices and isinstance(value, str) and value in choices:
        return float(choices.index(value) + 1)
    if kind == "Boolean":
        return float(value if isinstance(value, bool) else str(value).lower() in ("true", "1"))
    return float(value)


def scenario_for_run(scenario: Scenario, targets: dict[str, Target], values: dict[str, Any],
                     calm_rms: tuple[float, float] | None) -> tuple[Scenario, tuple[float, float] | None]:
    """The scenario of one run and its noise standard deviation (V, per motor)."""
    run = _run_scenario(scenario, targets, values)
    disturbance = run.disturbance
    if not disturbance.enabled:
        return run, None
    if disturbance.std is not None:
        return run, disturbance.std
    return run, (disturbance.scale * calm_rms[0], disturbance.scale * calm_rms[1])


def _check_types(values: dict[str, Any], targets: dict[str, Target], where: str) -> None:
    # The model description's types are the study file's: a grid's `true` or 1.5, or a
    # Monte Carlo draw, for an Integer parameter (counts_pitch, a choice's code) used to run
    # as 1 or round(1.5), and runs.csv then named a value that never ran.
    for name, value in values.items():
        t = targets[name]
        if t.role in ("disturbance", "scenario") and t.type == "Real":
            continue  # scale and step: numbers the study file's parser checked
        kind = "Integer" if t.role == "disturbance" else t.type  # the noise's seed
        try:
            typed_value(name, kind, value.item() if hasattr(value, "item") else value)
        except FMUError as exc:
            real = (" (ranges, factors and Monte Carlo draws give real numbers: list its "
                    "values instead)") if kind != "Real" and isinstance(value, float) else ""
            raise ConfigError(f"{where}: {exc}{real}") from None


def _run_scenario(scenario: Scenario, targets: dict[str, Target], values: dict[str, Any]) -> Scenario:
    tables = {role: dict(_table(scenario, role)) for role in ("plant", "controller", "estimator")}
    disturbance = scenario.disturbance
    step = scenario.step
    for name, value in values.items():
        t = targets[name]
        if t.type == "Integer" or t.role == "disturbance" and t.variable == "seed":
            value = int(round(value))
        elif t.type == "Boolean":
            value = bool(value)
        if t.role == "disturbance":
            disturbance = replace(disturbance, **{t.variable: value})
        elif t.role == "scenario":
            step = float(value)
        else:
            tables[t.role][t.variable] = value
    # An FMU's refusal of a run's value names the study file, not the scenario's.
    sources = {f"{targets[n].role}.{targets[n].variable}": targets[n].source for n in values
               if targets[n].source is not None}
    return scenario.with_changes(plant_values=tables["plant"],
                                 controller_values=tables["controller"],
                                 estimator_values=tables["estimator"], disturbance=disturbance,
                                 value_sources={**scenario.value_sources, **sources},
                                 step=step)


def check_runs(scenario: Scenario, targets: dict[str, Target], runs: list[dict[str, Any]],
               source: Path, judged_from: float | None = None, models: bool = True) -> None:
    """Every planned run must be one that can run, found before any run rather than by the
    run that has it: its sample time fits the scenario; with ``models``, its plant and the
    controller's model are valid parameter sets (not a yaw inertia below the part that turns
    with pitch, nor an inertia of 0: values chosen on a grid; random draws that leave the
    valid set are recorded as failed runs instead); with ``judged_from`` (s), it records
    :data:`MIN_STEADY_WINDOW` s from that time at least.

    Raises
    ------
    ConfigError
        Naming the study file and the run's values.
    """
    varied = {t.role for t in targets.values()}
    checked_steps: set[float] = set()
    for values in runs:
        where = f"{source}: the run with " + ", ".join(f"{k} = {v!r}" for k, v in values.items())
        _check_types(values, targets, where)
        run = _run_scenario(scenario, targets, values)
        if run.step not in checked_steps:
            run.check_size(where)
            last = (run.steps - 1) * run.step
            if judged_from is not None and last - judged_from < MIN_STEADY_WINDOW:
                raise ConfigError(f"{where}: its last sample is at {last:g} s, less than "
                                  f"{MIN_STEADY_WINDOW:g} s into the steady error's window (from "
                                  f"{judged_from:g} s): too short to judge its oscillations")
            checked_steps.add(run.step)
        if not models:
            continue
        try:
            if "plant" in varied:
                run.plant_parameters()
            if varied & {"controller", "estimator"}:
                run.controller_model()
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
