"""pythonfmu slave of the IPBSMC FMU: the controller interface around ``fmu_src.control``
(sampled-data semantics in fmu_slave/controller_interface.py)."""
from __future__ import annotations

from fmu_slave.controller_interface import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS,
                                            ControllerSlave, common_parameters,
                                            gain_parameters, state_locals)
from fmu_slave.variables import choice_parameter, real_output
from fmu_src.control import GAIN_NAMES, INTEGRAL_INITS, IPBSMCController, IPBSMCGains, IPBSMCLaw

INTEGRAL_INIT = choice_parameter("integral_init", "surface", INTEGRAL_INITS,
                                 "How the error integrals start: so that s(0) = 0 (no reaching "
                                 "phase; 0 on an axis with lambda_i = 0), or at 0")

GAIN_DOC = {
    "lambda_theta": ("1/s", "Sliding-surface proportional weight, pitch"),
    "lambda_psi": ("1/s", "Sliding-surface proportional weight, yaw"),
    "lambda_i_theta": ("1/s2", "Sliding-surface integral weight, pitch"),
    "lambda_i_psi": ("1/s2", "Sliding-surface integral weight, yaw"),
    "gamma_theta": ("N.m", "Robustness gain, pitch"),
    "gamma_psi": ("N.m", "Robustness gain, yaw"),
    "phi": ("rad/s", "Boundary layer of tanh(s/phi) (phi = 1: the paper's eq. 19)"),
    "use_sign": (None, "Use sign(s) (eq. 18) instead of tanh(s/phi)"),
    "passivity_term": (None, "Keep the passivity term -1/2 dM/dt s of eq. 17 (false: the "
                             "law without it, for the ablation)"),
}


class IPBSMC(ControllerSlave):
    """Passivity-based integral sliding mode control of the Aero 2 (paper eqs. 10-25)."""

    description = ("IPBSMC: passivity-based integral sliding mode controller for the "
                   "Quanser Aero 2, pitch and yaw tracking")
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    GAINS = GAIN_NAMES
    STATE = ("e_int_theta", "e_int_psi")
    VARIABLES = (
        *CONTROLLER_INPUTS,
        *CONTROLLER_OUTPUTS,
        real_output("lyapunov_V", "J", "Lyapunov function V = 1/2 s^T M(theta) s of the "
                                       "controller's model, from the measurements"),
        real_output("lyapunov_V_dot", "W", "V's rate since the previous evaluation, "
                                           "(V(t) - V(t_prev)) / (t - t_prev) (0 at the first)"),
        real_output("reaching_rate", "W", "-sum gamma_i s_i sigma(s_i): V' with a perfect "
                                          "model and no limit; V' above it breaks the identity"),
        *gain_parameters(IPBSMCGains(), GAIN_DOC, positive=("phi",)),
        INTEGRAL_INIT,
        *common_parameters(),
        *state_locals((("e_int_theta", "rad.s", "Integral of the pitch error (controller state)"),
                       ("e_int_psi", "rad.s", "Integral of the yaw error (controller state)"),
                       ("lyapunov_t", "s", "Time of the last evaluation of lyapunov_V"))),
    )

    def make_controller(self, model, gains):
        return IPBSMCController(IPBSMCLaw(model, IPBSMCGains(**gains)), INTEGRAL_INIT.name_of(self.integral_init))

    def _evaluate(self, t, h=0.0):
        super()._evaluate(t, h)
        value, self.reaching_rate = self._controller.law.lyapunov(self.theta, self.s_theta,
                                                                  self.s_psi)
        # Over the time since the last evaluation, not the step about to be taken: an
        # importer may vary h, and the first doStep repeats the initialisation's instant
        # (h = 0 is the initialisation itself: no earlier value to difference with).
        elapsed = t - self.lyapunov_t
        self.lyapunov_V_dot = (value - self.lyapunov_V) / elapsed if h > 0 and elapsed > 0 else 0.0
        self.lyapunov_V, self.lyapunov_t = value, t
