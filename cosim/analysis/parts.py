"""The parts of a scenario's loop for the linear analysis, built as their FMUs build them:
the controller of the ``[controller]`` gains, the estimator of ``[estimator]``, the references
at rest, and the plant the linear model is taken of."""
from __future__ import annotations

from dataclasses import fields
from typing import Any, Callable

from cosim.exceptions import ConfigError
from cosim.scenarios.scenario import Scenario
from fmu_src.baselines import (LQRController, LQRWeights, PIDController, PIDGains,
                               SMCController, SMCGains)
from fmu_src.control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.estimation import EstimatorSettings, make_estimator
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import PARAMETER_NAMES, PlantParameters

from .loop import Reference, SampledLoop

# name -> (gains dataclass, the controller of a model, those gains and IPBSMC's integral_init)
CONTROLLERS: dict[str, tuple[type, Callable[[PlantParameters, Any, str], Any]]] = {
    "IPBSMC": (IPBSMCGains,
               lambda model, gains, start: IPBSMCController(IPBSMCLaw(model, gains), start)),
    "PID": (PIDGains, lambda model, gains, _: PIDController(model, gains)),
    "LQR": (LQRWeights, lambda model, gains, _: LQRController(model, gains)),
    "SMC": (SMCGains, lambda model, gains, _: SMCController(model, gains)),
}


def controller_of(scenario: Scenario, name: str) -> Any:
    """The controller ``name`` (a key of :data:`CONTROLLERS`) with the scenario's
    ``[controller]`` gains and model, as its FMU builds it.

    Raises
    ------
    ConfigError
        For another controller, a ``[controller]`` field that is neither one of its gains
        nor a model parameter, an invalid gain, or ``use_sign`` (sign(s) has no slope at
        s = 0, so no linear equivalent; tanh(s/phi) has, gamma/phi).
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"--controller {name!r}: the linear analysis knows "
                          f"{', '.join(CONTROLLERS)}")
    gains_type, make = CONTROLLERS[name]
    gain_names = {f.name for f in fields(gains_type)}
    values = scenario.controller_values
    known = gain_names | set(PARAMETER_NAMES) | ({"integral_init"} if name == "IPBSMC" else set())
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{scenario.source}: field 'controller.{unknown[0]}': not a gain of "
                          f"{name} nor a model parameter (the linear analysis reads only those)")
    try:
        gains = gains_type(**{k: v for k, v in values.items() if k in gain_names})
        controller = make(scenario.controller_model(), gains,
                          values.get("integral_init", "surface"))
    except (ParameterError, TypeError) as exc:
        raise ConfigError(f"{scenario.source}: [controller]: {exc}") from None
    if getattr(gains, "use_sign", False):
        raise ConfigError(f"{scenario.source}: field 'controller.use_sign': sign(s) has no "
                          f"slope at s = 0, so the loop has no linear model (tanh(s/phi) has)")
    return controller


def estimator_of(scenario: Scenario) -> Any:
    """The scenario's estimator (``[estimator]``), with the controller's parameter set as its
    model, as the estimator FMU builds it.

    Raises
    ------
    ConfigError
        Without ``method`` (the analysis does not guess the FMU's default), for a field that
        is neither a setting nor a model parameter, or an invalid value.
    """
    values = scenario.estimator_values
    if "method" not in values:
        raise ConfigError(f"{scenario.source}: missing field 'estimator.method': the linear "
                          f"analysis needs the loop's estimator named (the shipped scenarios "
                          f"say method = \"levant\")")
    setting_names = {f.name for f in fields(EstimatorSettings)}
    unknown = sorted(set(values) - setting_names - set(PARAMETER_NAMES) - {"method", "sample_time"})
    if unknown:
        raise ConfigError(f"{scenario.source}: field 'estimator.{unknown[0]}': not an "
                          f"estimator setting nor a model parameter")
    start = scenario.estimator_start_values()
    try:
        model = PlantParameters(**{k: v for k, v in start.items() if k in PARAMETER_NAMES})
        settings = EstimatorSettings(**{k: v for k, v in values.items() if k in setting_names})
        estimator = make_estimator(values["method"], model, settings)
        if hasattr(estimator, "filters"):  # the Kalman filter's gains, refused if unstable
            estimator.filters(scenario.step)
    except (ParameterError, TypeError) as exc:
        raise ConfigError(f"{scenario.source}: [estimator]: {exc}") from None
    return estimator


def rest_reference(reference: Any) -> Reference:
    """The reference at rest at its offset (rad): r = offset, r' = r'' = 0."""
    return (float(reference.offset), 0.0, 0.0)


FRICTION = ("Fc_pitch", "Fc_yaw", "Fs_pitch", "Fs_yaw")
"""The friction parameters :func:`linear_plant` takes out (N*m)."""


def linear_plant(plant: PlantParameters) -> PlantParameters:
    """The plant the linear model is taken of: exact encoders (the quantiser as its unit
    gain) and no Coulomb or static friction. Coulomb friction is a torque of constant size
    that only changes sign when the axis reverses: its slope is 0 wherever the rate exceeds
    omega_c, and its slope at rest, Fc / omega_c (150 times the yaw's viscous damping), is
    the tanh's smoothing, not a damping the moving loop feels; stiction holds an axis at
    rest, where a Jacobian would see no motion at all."""
    return plant.with_values(counts_pitch=0, counts_yaw=0, **dict.fromkeys(FRICTION, 0.0))


def sampled_loop(scenario: Scenario, controller: str = "IPBSMC",
                 plant: PlantParameters | None = None) -> SampledLoop:
    """The scenario's loop with ``controller``, its references at rest at their offsets;
    ``plant`` replaces the scenario's plant (default: the scenario's)."""
    reference = (rest_reference(scenario.reference_theta), rest_reference(scenario.reference_psi))
    return SampledLoop(plant or scenario.plant_parameters(), scenario.controller_model(),
                       estimator_of(scenario), controller_of(scenario, controller),
                       scenario.step, reference)
