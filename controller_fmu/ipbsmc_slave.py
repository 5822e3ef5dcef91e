"""pythonfmu slave of the IPBSMC FMU: FMI variables and doStep around ``fmu_src.control``.

Sampled-data semantics: ``doStep(t, h)`` evaluates the law from the inputs present at t,
holds the voltages over [t, t + h] and advances the error integral by h*e. The outputs
therefore have no direct feedthrough in FMI terms: they change only in doStep.
"""
from __future__ import annotations

from fmu_slave.guarded import GuardedSlave
from fmu_slave.plant_interface import model_parameters, plant_parameters_of
from fmu_slave.variables import (FINITE, NON_NEGATIVE, POSITIVE, parameter, real_input,
                                 real_local, real_output)
from fmu_src.control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.exceptions import ParameterError
from fmu_src.reference import Sinusoid

_GAIN_DOC = {
    "lambda_theta": ("1/s", "Sliding-surface proportional weight, pitch"),
    "lambda_psi": ("1/s", "Sliding-surface proportional weight, yaw"),
    "lambda_i_theta": ("1/s2", "Sliding-surface integral weight, pitch"),
    "lambda_i_psi": ("1/s2", "Sliding-surface integral weight, yaw"),
    "gamma_theta": ("N.m", "Robustness gain, pitch"),
    "gamma_psi": ("N.m", "Robustness gain, yaw"),
}
_REFERENCE_DOC = {
    "amplitude": ("rad", "amplitude"),
    "frequency": ("Hz", "frequency"),
    "phase": ("rad", "phase"),
    "offset": ("rad", "offset"),
}
_BOOLEAN = (lambda v: isinstance(v, bool), "true or false")


def _gain_parameters():
    defaults = IPBSMCGains()
    for name, (unit, doc) in _GAIN_DOC.items():
        yield parameter(name, getattr(defaults, name), unit, doc, check=NON_NEGATIVE, tunable=True)
    yield parameter("phi", defaults.phi, "rad/s",
                    "Boundary layer of tanh(s/phi) (phi = 1: the paper's eq. 19)",
                    check=POSITIVE, tunable=True)


def _reference_parameters():
    defaults = Sinusoid()
    for axis in ("theta", "psi"):
        for field, (unit, doc) in _REFERENCE_DOC.items():
            check = NON_NEGATIVE if field == "frequency" else FINITE
            yield parameter(f"{axis}_ref_{field}", getattr(defaults, field), unit,
                            f"Internal reference {doc}, {axis}", check=check, tunable=True)


class IPBSMC(GuardedSlave):
    """Passivity-based integral sliding mode control of the Aero 2 (paper eqs. 10-25)."""

    description = ("IPBSMC: passivity-based integral sliding mode controller for the "
                   "Quanser Aero 2, pitch and yaw tracking")
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    VARIABLES = (
        real_input("theta", "rad", "Measured pitch angle"),
        real_input("psi", "rad", "Measured yaw angle"),
        real_input("theta_dot", "rad/s", "Measured pitch rate"),
        real_input("psi_dot", "rad/s", "Measured yaw rate"),
        real_input("theta_ref", "rad", "Pitch reference (unused if internal_reference)"),
        real_input("psi_ref", "rad", "Yaw reference (unused if internal_reference)"),
        real_input("theta_ref_dot", "rad/s", "Pitch reference rate"),
        real_input("psi_ref_dot", "rad/s", "Yaw reference rate"),
        real_input("theta_ref_ddot", "rad/s2", "Pitch reference acceleration"),
        real_input("psi_ref_ddot", "rad/s2", "Yaw reference acceleration"),
        real_output("Vp", "V", "Front (pitch) motor voltage, limited to +-V_max"),
        real_output("Vy", "V", "Rear (yaw) motor voltage, limited to +-V_max"),
        real_output("s_theta", "rad/s", "Sliding variable, pitch (eq. 10)"),
        real_output("s_psi", "rad/s", "Sliding variable, yaw (eq. 10)"),
        real_output("e_theta", "rad", "Tracking error theta - theta_ref"),
        real_output("e_psi", "rad", "Tracking error psi - psi_ref"),
        *_gain_parameters(),
        parameter("use_sign", False, None, "Use sign(s) (eq. 18) instead of tanh(s/phi)",
                  check=_BOOLEAN, tunable=True, kind="Boolean"),
        parameter("internal_reference", False, None,
                  "Track the internal sinusoidal references instead of the reference inputs",
                  check=_BOOLEAN, kind="Boolean"),
        *_reference_parameters(),
        *model_parameters("Controller model: "),
        real_local("e_int_theta", "rad.s", "Integral of the pitch error (controller state)"),
        real_local("e_int_psi", "rad.s", "Integral of the yaw error (controller state)"),
    )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._controller: IPBSMCController | None = None
        self._ref_theta = self._ref_psi = Sinusoid()

    def configure(self) -> str | None:
        problem = self._build()
        if problem is None:
            self._evaluate(self._time)  # outputs are defined from initialisation on
        return problem

    def refresh(self) -> None:
        problem = self._build()
        if problem:
            self.report_error(problem)

    def _build(self) -> str | None:
        try:
            gains = IPBSMCGains(**{name: getattr(self, name) for name in (*_GAIN_DOC, "phi", "use_sign")})
            self._controller = IPBSMCController(IPBSMCLaw(plant_parameters_of(self), gains))
        except ParameterError as exc:
            return str(exc)
        self._ref_theta = Sinusoid(*(getattr(self, f"theta_ref_{f}") for f in _REFERENCE_DOC))
        self._ref_psi = Sinusoid(*(getattr(self, f"psi_ref_{f}") for f in _REFERENCE_DOC))
        return None

    def _references(self, t: float):
        if self.internal_reference:
            return self._ref_theta.evaluate(t), self._ref_psi.evaluate(t)
        return ((self.theta_ref, self.theta_ref_dot, self.theta_ref_ddot),
                (self.psi_ref, self.psi_ref_dot, self.psi_ref_ddot))

    def _evaluate(self, t: float, h: float = 0.0) -> None:
        ref_theta, ref_psi = self._references(t)
        out, e_int = self._controller.step(
            (self.theta, self.psi, self.theta_dot, self.psi_dot), ref_theta, ref_psi,
            (self.e_int_theta, self.e_int_psi), h)
        self.Vp, self.Vy = out.Vp, out.Vy
        self.s_theta, self.s_psi, self.e_theta, self.e_psi = out.s_theta, out.s_psi, out.e_theta, out.e_psi
        self.e_int_theta, self.e_int_psi = e_int

    def advance(self, t: float, h: float) -> str | None:
        self._evaluate(t, h)
        return None
