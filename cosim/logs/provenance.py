"""What produced a log: the comment lines a run of the project writes before its header,
and the run rebuilt from them, so that a closed-loop replay of a log the project wrote
needs nothing else (a lab's log has no such lines: ``replay --scenario`` supplies them).

The lines are readable (scenario, controller and gains, plant, sample time, version) and
one of them, ``# run: {...}``, holds the same as JSON: the scenario as it ran (references,
gains, disturbance, initial state), the system (components and connections), and the
simulated plant's parameters (or that the plant was a device).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cosim
from cosim.exceptions import ConfigError
from cosim.master.system import Connection, SystemSpec
from cosim.scenarios.scenario import Disturbance, MetricWindows, Scenario
from fmu_src.parameters import PlantParameters, parameters_from_mapping
from fmu_src.reference import Ramp, Reference, Sinusoid, Step

RUN_KEY = "run"
"""The metadata key of the JSON line."""
VOLTAGES = ("Vp, Vy: the voltages sent to the motors (the controller's, after its limit, "
            "plus the scenario's matched disturbance: what the amplifier gets); theta, psi: "
            "the encoders; theta_dot, psi_dot: the rate channels; theta_ref, psi_ref: the "
            "references")


@dataclass(frozen=True)
class RunRecord:
    """A run as its log describes it."""

    scenario: Scenario
    """As it ran: the controller's values, the plant's initial state, the disturbance."""
    spec: SystemSpec
    """The system it ran on (the plant component as it was: a device's, or a plant FMU)."""
    plant: PlantParameters | None
    """The simulated plant's parameters; None when the plant was a device."""
    device: str | None
    """What the device was (``Aero2HIL, backend emulator``...), or None."""


def run_comments(scenario: Scenario, spec: SystemSpec, controller: str,
                 device: str | None) -> list[str]:
    """The comment lines of a run's log (without ``#``)."""
    gains = ", ".join(f"{k} = {v}" for k, v in scenario.controller_values.items()) or "its defaults"
    if device is None:
        plant = f"{spec.components[spec.plant]}, parameter set {scenario.plant_set}"
        if scenario.plant_values:
            plant += " with " + ", ".join(f"{k} = {v}" for k, v in scenario.plant_values.items())
        parameters = scenario.plant_parameters().as_dict()
    else:
        plant, parameters = f"device {device}", None
    record = {"scenario": _scenario_dict(scenario), "system": _spec_dict(spec),
              "plant_parameters": parameters, "device": device}
    return [f"producer: ipbsmc-aero2 {cosim.__version__}, python -m cosim run "
            f"(format: docs/twin.md)",
            f"scenario: {scenario.name} ({scenario.source or 'built in code'})",
            f"controller: {controller}",
            f"gains: {gains}",
            f"plant: {plant}",
            f"sample_time: {scenario.step!r} s",
            f"columns: {VOLTAGES}",
            f"{RUN_KEY}: {json.dumps(record, default=_jsonable, allow_nan=True)}"]


def run_record(metadata: dict[str, str], source: Path) -> RunRecord | None:
    """The run a log's metadata describes, or None for a log without it (a lab's).

    Raises
    ------
    ConfigError
        If the ``run`` line is there but not one this version reads.
    """
    text = metadata.get(RUN_KEY)
    if text is None:
        return None
    try:
        data = json.loads(text)
        scenario = _scenario_of(data["scenario"])
        spec = _spec_of(data["system"])
        parameters = data["plant_parameters"]
        plant = (None if parameters is None
                 else parameters_from_mapping(parameters, f"{source}: run"))
        return RunRecord(scenario, spec, plant, data["device"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{source}: its '# {RUN_KEY}:' line is not one this version reads "
                          f"({type(exc).__name__}: {exc}); give --scenario to replay it in "
                          f"closed loop") from None


def _jsonable(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON: {value!r}")


def _absolute_set(scenario: Scenario, name: str) -> str:
    """A parameter set as the scenario resolves it, a path made absolute (the log outlives
    the working directory)."""
    resolved = scenario._resolve(name)  # noqa: SLF001 - the scenario's own rule
    return str(Path(resolved).resolve()) if resolved.endswith(".toml") else resolved


def _scenario_dict(scenario: Scenario) -> dict[str, Any]:
    data = asdict(scenario)
    data["plant_set"] = _absolute_set(scenario, scenario.plant_set)
    data["controller_set"] = _absolute_set(scenario, scenario.controller_set)
    data["source"] = str(scenario.source) if scenario.source is not None else None
    return data


def _reference_of(data: dict[str, Any]) -> Sinusoid | Reference:
    if "sinusoids" not in data:
        return Sinusoid(**data)
    return Reference(data["offset"], tuple(Sinusoid(**s) for s in data["sinusoids"]),
                     tuple(Step(**s) for s in data["steps"]),
                     tuple(Ramp(**r) for r in data["ramps"]), data["prefilter_omega"])


def _scenario_of(data: dict[str, Any]) -> Scenario:
    d = dict(data["disturbance"])
    if d["std"] is not None:
        d["std"] = tuple(float(v) for v in d["std"])
    values = {**data, "reference_theta": _reference_of(data["reference_theta"]),
              "reference_psi": _reference_of(data["reference_psi"]),
              "disturbance": Disturbance(**d), "metrics": MetricWindows(**data["metrics"]),
              "source": Path(data["source"]) if data["source"] else None,
              "duration": float(data["duration"]), "step": float(data["step"])}
    scenario = Scenario(**values)
    if not (math.isfinite(scenario.step) and scenario.step > 0):
        raise ValueError(f"step {scenario.step!r}")
    return scenario


def _spec_dict(spec: SystemSpec) -> dict[str, Any]:
    return {"components": dict(spec.components),
            "connections": [[c.source, c.source_var, c.target, c.target_var]
                            for c in spec.connections],
            "order": list(spec.order),
            "plant": spec.plant, "controller": spec.controller, "estimator": spec.estimator,
            "source": str(spec.source), "description": spec.description}


def _spec_of(data: dict[str, Any]) -> SystemSpec:
    connections = [Connection(*(str(part) for part in c)) for c in data["connections"]]
    return SystemSpec(dict(data["components"]), connections, list(data["order"]), data["plant"],
                      data["controller"], Path(data["source"]), data["description"],
                      data["estimator"])
