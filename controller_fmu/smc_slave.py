"""pythonfmu slave of the SMC FMU: conventional sliding mode control, s = e' + lambda e
(``fmu_src.baselines``)."""
from __future__ import annotations

from fmu_slave.controller_interface import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS,
                                            ControllerSlave, common_parameters,
                                            gain_parameters)
from fmu_src.baselines import SMC_GAIN_NAMES, SMCController, SMCGains

GAIN_DOC = {
    "lambda_theta": ("1/s", "Sliding-surface slope, pitch"),
    "lambda_psi": ("1/s", "Sliding-surface slope, yaw"),
    "gamma_theta": ("N.m", "Switching gain, pitch"),
    "gamma_psi": ("N.m", "Switching gain, yaw"),
    "phi": ("rad/s", "Boundary layer of tanh(s/phi)"),
    "use_sign": (None, "Use sign(s) instead of tanh(s/phi)"),
}


class SMC(ControllerSlave):
    """Conventional SMC baseline with IPBSMC's interface."""

    description = "Conventional sliding mode baseline for the Quanser Aero 2 (IPBSMC's interface)"
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    GAINS = SMC_GAIN_NAMES
    VARIABLES = (
        *CONTROLLER_INPUTS,
        *CONTROLLER_OUTPUTS,
        *gain_parameters(SMCGains(), GAIN_DOC, positive=("phi",)),
        *common_parameters(),
    )

    def make_controller(self, model, gains):
        return SMCController(model, SMCGains(**gains))
