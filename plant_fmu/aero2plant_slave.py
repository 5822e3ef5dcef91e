"""pythonfmu slave of the Aero2Plant FMU: FMI variables and doStep around ``fmu_src.plant``.

The module and the libraries it imports are bundled under names unique to this FMU by
``cosim build`` (see cosim/fmus/build.py), so that it can share a process with other FMUs.
"""
from __future__ import annotations

import math

from fmu_slave.guarded import GuardedSlave
from fmu_slave.plant_interface import (PLANT_INPUTS, PLANT_OUTPUTS, model_parameters,
                                       plant_parameters_of, true_outputs)
from fmu_slave.variables import parameter, real_local
from fmu_src.exceptions import ParameterError
from fmu_src.parameters import PITCH_STOP
from fmu_src.plant import MAX_SUBSTEP, initial_state
from fmu_src.unit import Aero2Unit


MIN_SUBSTEP = 1e-6
"""s. A shorter RK4 substep buys no accuracy (tests/test_plant_accuracy.py: 1e-9 rad at
2 ms) and a 1e-300 one never finishes its first doStep."""
INITIAL_YAW_LIMIT = 100.0
"""rad: yaw turns freely, but a start beyond some turns is a typo, not an experiment."""
INITIAL_RATE_LIMIT = 20.0
"""rad/s: several times what the rotors' 24 V can reach in a lab's motion."""


def _within(limit: float, unit: str):
    return (lambda v: math.isfinite(v) and abs(v) <= limit, f"within +-{limit:g} {unit}")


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
        *true_outputs("the plant's state"),
        *model_parameters(),
        parameter("theta_0", 0.0, "rad", "Initial pitch angle (within +-theta_stop)",
                  check=_within(PITCH_STOP, "rad")),
        parameter("psi_0", 0.0, "rad", "Initial yaw angle", check=_within(INITIAL_YAW_LIMIT, "rad")),
        parameter("theta_dot_0", 0.0, "rad/s", "Initial pitch rate",
                  check=_within(INITIAL_RATE_LIMIT, "rad/s")),
        parameter("psi_dot_0", 0.0, "rad/s", "Initial yaw rate",
                  check=_within(INITIAL_RATE_LIMIT, "rad/s")),
        parameter("max_substep", MAX_SUBSTEP, "s",
                  "Longest internal RK4 step inside one communication step",
                  check=(lambda v: MIN_SUBSTEP <= v <= 1.0, f"in [{MIN_SUBSTEP:g}, 1] s")),
        real_local("w_p", "V", "Voltage reaching the front rotor (after lag)"),
        real_local("w_y", "V", "Voltage reaching the rear rotor (after lag)"),
    )
    INITIAL_DEPENDENCIES = {
        "theta": ("theta_0", "counts_pitch"),
        "psi": ("psi_0", "counts_yaw"),
        "theta_dot": ("theta_dot_0", "rate_window"),
        "psi_dot": ("psi_dot_0", "rate_window"),
        "theta_true": ("theta_0",),
        "psi_true": ("psi_0",),
        "theta_dot_true": ("theta_dot_0",),
        "psi_dot_true": ("psi_dot_0",),
    }
    EXTRA_STATE = (*GuardedSlave.EXTRA_STATE, "_histories")
    """The rate channels' recent encoder readings and the delays' recent commands and
    samples belong to a saved FMU state."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._unit: Aero2Unit | None = None
        self._histories: tuple[tuple[float, ...], ...] = ((), (), ())

    def configure(self) -> str | None:
        try:
            params = plant_parameters_of(self)
        except ParameterError as exc:
            return str(exc)
        if abs(self.theta_0) > params.theta_stop:
            return (f"theta_0 = {self.theta_0!r} rad is beyond the pitch end-stops "
                    f"(theta_stop = {params.theta_stop!r} rad)")
        self._unit = Aero2Unit(params, self.max_substep)
        self._store(self._initial_state(), self._time)
        return None

    def _initial_state(self):
        return initial_state(self.theta_0, self.psi_0, self.theta_dot_0, self.psi_dot_0)

    def initial_outputs(self) -> None:
        # The outputs are InitialUnknowns (theta of theta_0, ...): importers such as
        # libcosim read them in initialisation mode to seed the connected inputs.
        unit = Aero2Unit(plant_parameters_of(self))
        state = self._initial_state()
        self.theta, self.psi, self.theta_dot, self.psi_dot = unit.measure(state, self._time)
        self.theta_true, self.psi_true, self.theta_dot_true, self.psi_dot_true = state[:4]

    def refresh(self) -> None:
        # A restored FMU state carries its own parameter values: rebuild the model from them.
        if self._unit is not None:
            self._unit = Aero2Unit(plant_parameters_of(self), self.max_substep)
            self._unit.histories = self._histories

    def _store(self, state, t: float) -> None:
        (self.theta_true, self.psi_true, self.theta_dot_true, self.psi_dot_true,
         self.w_p, self.w_y) = state
        self.theta, self.psi, self.theta_dot, self.psi_dot = self._unit.measure(state, t)
        self._histories = self._unit.histories

    def advance(self, t: float, h: float) -> str | None:
        state = (self.theta_true, self.psi_true, self.theta_dot_true, self.psi_dot_true,
                 self.w_p, self.w_y)
        self._store(self._unit.step(state, t, h, self.Vp, self.Vy, self.dVp, self.dVy), t + h)
        return None
