"""pythonfmu slave of the Aero2Plant FMU: FMI variables and doStep around ``fmu_src.plant``.

The module and the libraries it imports are bundled under names unique to this FMU by
``cosim build`` (see cosim/fmus/build.py), so that it can share a process with other FMUs.
"""
from __future__ import annotations

from fmu_slave.guarded import GuardedSlave
from fmu_slave.plant_interface import (PLANT_INPUTS, PLANT_OUTPUTS, model_parameters,
                                       plant_parameters_of)
from fmu_slave.variables import parameter, real_local
from fmu_src.exceptions import ParameterError
from fmu_src.plant import MAX_SUBSTEP, Aero2Plant as PlantModel, initial_state, quantize


class Aero2Plant(GuardedSlave):
    """The Quanser Aero 2 (paper eqs. 1-7, general form of docs/model.md)."""

    description = ("Quanser Aero 2 2-DOF helicopter: pitch/yaw dynamics, voltage limit, "
                   "optional rotor lag, yaw friction and encoder quantization")
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    VARIABLES = (
        *PLANT_INPUTS,
        *PLANT_OUTPUTS,
        *model_parameters(),
        parameter("theta_0", 0.0, "rad", "Initial pitch angle"),
        parameter("psi_0", 0.0, "rad", "Initial yaw angle"),
        parameter("theta_dot_0", 0.0, "rad/s", "Initial pitch rate"),
        parameter("psi_dot_0", 0.0, "rad/s", "Initial yaw rate"),
        parameter("max_substep", MAX_SUBSTEP, "s",
                  "Longest internal RK4 step inside one communication step",
                  check=(lambda v: 0 < v <= 1.0, "in (0, 1] s")),
        real_local("theta_true", "rad", "Pitch angle state (before quantization)"),
        real_local("psi_true", "rad", "Yaw angle state (before quantization)"),
        real_local("w_p", "V", "Voltage reaching the front rotor (after lag)"),
        real_local("w_y", "V", "Voltage reaching the rear rotor (after lag)"),
    )
    INITIAL_DEPENDENCIES = {
        "theta": ("theta_0", "counts_pitch"),
        "psi": ("psi_0", "counts_yaw"),
        "theta_dot": ("theta_dot_0",),
        "psi_dot": ("psi_dot_0",),
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._plant: PlantModel | None = None

    def configure(self) -> str | None:
        try:
            params = plant_parameters_of(self)
        except ParameterError as exc:
            return str(exc)
        self._plant = PlantModel(params, self.max_substep)
        state = initial_state(self.theta_0, self.psi_0, self.theta_dot_0, self.psi_dot_0)
        self._store(state)
        return None

    def initial_outputs(self) -> None:
        # The outputs are InitialUnknowns (theta of theta_0, ...): importers such as
        # libcosim read them in initialisation mode to seed the connected inputs.
        self.theta = quantize(self.theta_0, self.counts_pitch)
        self.psi = quantize(self.psi_0, self.counts_yaw)
        self.theta_dot, self.psi_dot = self.theta_dot_0, self.psi_dot_0

    def refresh(self) -> None:
        # A restored FMU state carries its own parameter values: rebuild the model from them.
        if self._plant is not None:
            self._plant = PlantModel(plant_parameters_of(self), self.max_substep)

    def _store(self, state) -> None:
        (self.theta_true, self.psi_true, self.theta_dot, self.psi_dot,
         self.w_p, self.w_y) = state
        self.theta, self.psi, _, _ = self._plant.measure(state)

    def advance(self, t: float, h: float) -> str | None:
        state = (self.theta_true, self.psi_true, self.theta_dot, self.psi_dot, self.w_p, self.w_y)
        self._store(self._plant.step(state, self.Vp, self.Vy, self.dVp, self.dVy, h))
        return None
