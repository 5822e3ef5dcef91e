"""pythonfmu slave of the LQR FMU: LQR with integral action (conditional-integration
anti-windup) on the model linearised about level flight, plus the model's feed-forward along
the reference; K from scipy's Riccati solver at initialisation, from the FMU's own model
parameters (``fmu_src.baselines``). The FMU needs scipy on the target."""
from __future__ import annotations

from fmu_slave.controller_interface import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS,
                                            REFERENCE_FEEDFORWARD_DOC, ControllerSlave,
                                            common_parameters, gain_parameters, state_locals)
from fmu_slave.variables import local
from fmu_src.baselines import LQR_GAIN_NAMES, LQR_STATE, LQRController, LQRWeights

GAIN_DOC = {
    "q_theta": ("1", "Cost weight of the pitch error, 1/rad2"),
    "q_psi": ("1", "Cost weight of the yaw error, 1/rad2"),
    "q_theta_dot": ("1", "Cost weight of the pitch rate error, s2/rad2"),
    "q_psi_dot": ("1", "Cost weight of the yaw rate error, s2/rad2"),
    "q_int_theta": ("1", "Cost weight of the pitch error integral, 1/(rad.s)2"),
    "q_int_psi": ("1", "Cost weight of the yaw error integral, 1/(rad.s)2"),
    "r": ("1", "Cost weight of each motor voltage, 1/V2"),
    **REFERENCE_FEEDFORWARD_DOC,
}
_STATE_NAMES = ("e_theta", "e_psi", "e_theta_dot", "e_psi_dot", "e_int_theta", "e_int_psi")
GAIN_MATRIX = tuple(f"K_{motor}_{state}" for motor in ("Vp", "Vy") for state in _STATE_NAMES)
"""Locals that show the computed K (V per state unit), row-major."""


class LQR(ControllerSlave):
    """LQR baseline with IPBSMC's interface."""

    description = "LQR baseline with integral action for the Quanser Aero 2 (IPBSMC's interface)"
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    GAINS = LQR_GAIN_NAMES
    STATE = LQR_STATE
    VARIABLES = (
        *CONTROLLER_INPUTS,
        *CONTROLLER_OUTPUTS,
        *gain_parameters(LQRWeights(), GAIN_DOC, positive=("r",)),
        *common_parameters(),
        *state_locals((("e_int_theta", "rad.s", "Integral of the pitch error (controller state)"),
                       ("e_int_psi", "rad.s", "Integral of the yaw error (controller state)"))),
        *(local(name, "Real", None, "LQR gain computed at initialisation") for name in GAIN_MATRIX),
    )

    def make_controller(self, model, gains):
        controller = LQRController(model, LQRWeights(**gains))
        for name, value in zip(GAIN_MATRIX, (k for row in controller.gain for k in row)):
            setattr(self, name, value)
        return controller
