"""pythonfmu slave of the PID FMU: per-axis PID on the errors of the angle and rate inputs,
conditional-integration anti-windup, the model's feed-forward along the reference and
decoupling (``fmu_src.baselines``)."""
from __future__ import annotations

from fmu_slave.controller_interface import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS,
                                            REFERENCE_FEEDFORWARD_DOC, ControllerSlave,
                                            common_parameters, gain_parameters, state_locals)
from fmu_src.baselines import PID_GAIN_NAMES, PID_STATE, PIDController, PIDGains

GAIN_DOC = {
    "kp_theta": ("N.m/rad", "Proportional gain, pitch"),
    "ki_theta": ("N.m/rad.s", "Integral gain, pitch"),
    "kd_theta": ("N.m.s/rad", "Derivative gain, pitch, on theta_dot - theta_ref_dot"),
    "kp_psi": ("N.m/rad", "Proportional gain, yaw"),
    "ki_psi": ("N.m/rad.s", "Integral gain, yaw"),
    "kd_psi": ("N.m.s/rad", "Derivative gain, yaw, on psi_dot - psi_ref_dot"),
    **REFERENCE_FEEDFORWARD_DOC,
}


class PID(ControllerSlave):
    """PID baseline with IPBSMC's interface."""

    description = "PID baseline for the Quanser Aero 2 (IPBSMC's interface)"
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    GAINS = PID_GAIN_NAMES
    STATE = PID_STATE
    VARIABLES = (
        *CONTROLLER_INPUTS,
        *CONTROLLER_OUTPUTS,
        *gain_parameters(PIDGains(), GAIN_DOC),
        *common_parameters(),
        *state_locals((("i_theta", "N.m", "Integral term, pitch (controller state)"),
                       ("i_psi", "N.m", "Integral term, yaw (controller state)"))),
    )

    def make_controller(self, model, gains):
        return PIDController(model, PIDGains(**gains))
