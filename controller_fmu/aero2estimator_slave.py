"""pythonfmu slave of the Aero2Estimator FMU: the controller's sensing, between the plant's
sensors and any controller, around ``fmu_src.estimation``.

It takes what the Aero 2 reports (encoder angles, the board's rate channels) and the
voltages the controller applied, and gives every controller the same angles and rates:
the comparison of controllers is then a comparison of control laws on one sensing. It
lives beside the controllers because on the hardware it runs on the controller's computer.

Sampled-data semantics, as the controllers': ``doStep(t, h)`` samples the inputs present
at t and its outputs over [t, t + h] are the estimate at t (no direct feedthrough), so in a
Gauss-Seidel order estimator-controller-plant the controller uses the estimate of the same
sample. The voltage inputs are those applied over the interval since the previous sample.
"""
from __future__ import annotations

from dataclasses import fields

from fmu_slave.guarded import GuardedSlave
from fmu_slave.plant_interface import model_parameters, plant_parameters_of
from fmu_slave.variables import POSITIVE, choice_parameter, parameter, real_input, real_output
from fmu_src.estimation import METHODS, EstimatorSettings, make_estimator
from fmu_src.exceptions import ParameterError

SETTINGS_DOC = {
    "cutoff_hz": ("Hz", "filtered_difference: cut-off of the first-order filter"),
    "levant_L_theta": ("rad/s2", "levant: bound on |theta''| (Lipschitz constant of the rate)"),
    "levant_L_psi": ("rad/s2", "levant: bound on |psi''| (Lipschitz constant of the rate)"),
    "process_std_V": ("V", "kalman: std of the unknown voltage on each motor"),
    "measurement_std_theta": ("rad", "kalman: std of the pitch encoder's error"),
    "measurement_std_psi": ("rad", "kalman: std of the yaw encoder's error"),
}
DEFAULT_METHOD = "filtered_difference"
METHOD = choice_parameter("method", DEFAULT_METHOD, METHODS, "Estimation method")


def _settings_parameters():
    defaults = EstimatorSettings()
    names = [f.name for f in fields(EstimatorSettings)]
    if sorted(names) != sorted(SETTINGS_DOC):
        raise RuntimeError(f"estimator settings {names} are not all documented")
    return tuple(parameter(name, getattr(defaults, name), unit, description, check=POSITIVE)
                 for name, (unit, description) in SETTINGS_DOC.items())


class Aero2Estimator(GuardedSlave):
    """Angles and rates of the Aero 2 from its encoders and rate channels."""

    description = ("Velocity estimation for the Quanser Aero 2: rate channels, filtered "
                   "difference, Levant's differentiator or a Kalman filter, the same for "
                   "every controller")
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    VARIABLES = (
        real_input("theta_enc", "rad", "Encoder pitch angle (the plant's theta)"),
        real_input("psi_enc", "rad", "Encoder yaw angle (the plant's psi)"),
        real_input("theta_rate", "rad/s", "Pitch rate channel (the plant's theta_dot)"),
        real_input("psi_rate", "rad/s", "Yaw rate channel (the plant's psi_dot)"),
        real_input("Vp_cmd", "V", "Front motor voltage applied since the previous sample"),
        real_input("Vy_cmd", "V", "Rear motor voltage applied since the previous sample"),
        real_output("theta", "rad", "Pitch angle for the controller"),
        real_output("psi", "rad", "Yaw angle for the controller"),
        real_output("theta_dot", "rad/s", "Estimated pitch rate"),
        real_output("psi_dot", "rad/s", "Estimated yaw rate"),
        METHOD,
        parameter("sample_time", 0.002, "s",
                  "The loop's communication step: a model-based method computes its gains "
                  "for it at initialisation, so that a configuration it cannot run is refused "
                  "before the first step", check=POSITIVE),
        *_settings_parameters(),
        *model_parameters("Estimator model: "),
    )
    EXTRA_STATE = (*GuardedSlave.EXTRA_STATE, "_state", "_interval")
    """The estimator's state and the interval since its last sample belong to a saved FMU
    state."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._estimator = None
        self._state: tuple[float, ...] = ()
        self._interval = 0.0

    def _build(self) -> str | None:
        try:
            settings = EstimatorSettings(**{name: getattr(self, name) for name in SETTINGS_DOC})
            self._estimator = make_estimator(METHOD.name_of(self.method), plant_parameters_of(self), settings)
            if hasattr(self._estimator, "filters"):  # the Kalman filter's gains and stability
                self._estimator.filters(self.sample_time)
        except ParameterError as exc:
            return str(exc)
        return None

    def _measurement(self) -> tuple[float, float, float, float]:
        return self.theta_enc, self.psi_enc, self.theta_rate, self.psi_rate

    def _output(self, estimate) -> None:
        self.theta, self.psi, self.theta_dot, self.psi_dot = estimate

    def initial_outputs(self) -> None:
        # Before initialisation ends the estimate is the measurement itself.
        self.theta, self.psi, self.theta_dot, self.psi_dot = self._measurement()

    def configure(self) -> str | None:
        problem = self._build()
        if problem is None:
            self._state = self._estimator.initial_state(self._measurement())
            self._interval = 0.0
            estimate, self._state = self._estimator.step(
                self._measurement(), (self.Vp_cmd, self.Vy_cmd), self._state, 0.0)
            self._output(estimate)
        return problem

    def refresh(self) -> None:
        problem = self._build()
        if problem:
            self.report_error(problem)

    def advance(self, t: float, h: float) -> str | None:
        # The interval since the previous sample is the previous step (0 at the first step,
        # whose sample is initialisation's again), and the voltage inputs were applied over
        # it. Taken as the step size, not as a difference of times: the same h every step.
        # _measurement() and _output() written out: this runs at every step
        estimate, self._state = self._estimator.step(
            (self.theta_enc, self.psi_enc, self.theta_rate, self.psi_rate),
            (self.Vp_cmd, self.Vy_cmd), self._state, self._interval)
        self._interval = h
        self.theta, self.psi, self.theta_dot, self.psi_dot = estimate
        return None
