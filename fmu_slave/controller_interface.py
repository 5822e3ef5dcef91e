"""The controller FMUs' shared interface and their common slave: measurements and
references in, limited voltages, sliding variables and errors out (every controller FMU has
exactly these inputs and outputs; IPBSMC adds its Lyapunov diagnostics as outputs), the controller's own model of the plant as
parameters, an optional internal sinusoidal reference, and the controller's state registered
as locals (so FMU get/set/serialize state restores it).

Sampled-data semantics, the same for every controller: ``doStep(t, h)`` evaluates the law
from the inputs present at t, holds the voltages over [t, t + h] and advances the
controller's state over h (its integrals held in a step whose demand saturated,
:func:`fmu_src.control.integrate_unless_saturated`). The controller's state starts at the
end of initialisation from the inputs present then (``initial_state``: an importer sets them
from the plant's initial outputs and the references at the start time in initialisation
mode), where the law is also evaluated once with h = 0. The outputs have no direct
feedthrough: they change only in doStep and at the end of initialisation.
"""
from __future__ import annotations

from typing import Any, ClassVar

from fmu_src.exceptions import ParameterError
from fmu_src.parameters import PlantParameters
from fmu_src.reference import Sinusoid

from .accessors import fetch_function, store_function
from .guarded import GuardedSlave
from .plant_interface import model_parameters, plant_parameters_of
from .variables import FINITE, NON_NEGATIVE, POSITIVE, Var, parameter, real_input, real_local, real_output

CONTROLLER_INPUTS = (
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
)
CONTROLLER_OUTPUTS = (
    real_output("Vp", "V", "Front (pitch) motor voltage, limited to +-V_max"),
    real_output("Vy", "V", "Rear (yaw) motor voltage, limited to +-V_max"),
    real_output("s_theta", "rad/s", "Sliding variable, pitch (a controller without one reports e' + 3 e)"),
    real_output("s_psi", "rad/s", "Sliding variable, yaw (a controller without one reports e' + 3 e)"),
    real_output("e_theta", "rad", "Tracking error theta - theta_ref"),
    real_output("e_psi", "rad", "Tracking error psi - psi_ref"),
)
BOOLEAN = (lambda v: isinstance(v, bool), "true or false")
REFERENCE_FEEDFORWARD_DOC = {
    "reference_feedforward": (None, "Feed forward the model's torque of the reference's motion, "
                                    "M(r) r'' + C(r, r') r' + F r', on top of G(r)"),
}
"""The gain doc of the PID's and the LQR's ``reference_feedforward`` (a Boolean gain)."""
_REFERENCE_DOC = {
    "amplitude": ("rad", "amplitude"),
    "frequency": ("Hz", "frequency"),
    "phase": ("rad", "phase"),
    "offset": ("rad", "offset"),
}


def gain_parameters(defaults: Any, docs: dict[str, tuple[str | None, str]],
                    positive: tuple[str, ...] = ()) -> tuple[Var, ...]:
    """Tunable parameters for the gains in ``docs`` (name -> unit, description), with the
    defaults of the gains dataclass ``defaults``."""
    variables = []
    for name, (unit, doc) in docs.items():
        value = getattr(defaults, name)
        if isinstance(value, bool):
            variables.append(parameter(name, value, None, doc, check=BOOLEAN, tunable=True,
                                       kind="Boolean"))
        else:
            variables.append(parameter(name, value, unit, doc, tunable=True,
                                       check=POSITIVE if name in positive else NON_NEGATIVE))
    return tuple(variables)


def _reference_parameters() -> tuple[Var, ...]:
    defaults = Sinusoid()
    return tuple(parameter(f"{axis}_ref_{field}", getattr(defaults, field), unit,
                           f"Internal reference {doc}, {axis}",
                           check=NON_NEGATIVE if field == "frequency" else FINITE, tunable=True)
                 for axis in ("theta", "psi") for field, (unit, doc) in _REFERENCE_DOC.items())


def common_parameters() -> tuple[Var, ...]:
    """The internal reference and the controller's model of the plant."""
    return (parameter("internal_reference", False, None,
                      "Track the internal sinusoidal references instead of the reference inputs",
                      check=BOOLEAN, kind="Boolean"),
            *_reference_parameters(),
            *model_parameters("Controller model: "))


def state_locals(names_units_docs: tuple[tuple[str, str, str], ...]) -> tuple[Var, ...]:
    """Locals for the controller's state."""
    return tuple(real_local(name, unit, doc) for name, unit, doc in names_units_docs)


class ControllerSlave(GuardedSlave):
    """Base of the controller slaves. A subclass lists its variables (the interface above,
    its gains, :func:`common_parameters`, its state locals), names its gains and state in
    :attr:`GAINS` and :attr:`STATE`, and builds its controller in :meth:`make_controller`."""

    GAINS: ClassVar[tuple[str, ...]] = ()
    STATE: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._controller = None
        self._ref_theta = self._ref_psi = Sinusoid()
        # The state's locals, fetched and stored at every step (fmu_slave.accessors)
        self._state_fetch, self._state_store = fetch_function(self.STATE), store_function(self.STATE)

    def make_controller(self, model: PlantParameters, gains: dict[str, Any]):
        """The controller object (with ``initial_state`` and ``step``); raise ParameterError."""
        raise NotImplementedError

    def configure(self) -> str | None:
        problem = self._build()
        if problem is None:
            ref_theta, ref_psi = self._references(self._time)
            self._state_store(self.__dict__,
                              self._controller.initial_state(self._measured(), ref_theta, ref_psi))
            self._evaluate(self._time)  # outputs are defined from initialisation on
        return problem

    def refresh(self) -> None:
        problem = self._build()
        if problem:
            self.report_error(problem)

    def _build(self) -> str | None:
        try:
            self._controller = self.make_controller(plant_parameters_of(self),
                                                    {name: getattr(self, name) for name in self.GAINS})
        except ParameterError as exc:
            return str(exc)
        self._ref_theta = Sinusoid(*(getattr(self, f"theta_ref_{f}") for f in _REFERENCE_DOC))
        self._ref_psi = Sinusoid(*(getattr(self, f"psi_ref_{f}") for f in _REFERENCE_DOC))
        return None

    def _measured(self) -> tuple[float, float, float, float]:
        return self.theta, self.psi, self.theta_dot, self.psi_dot

    def _references(self, t: float):
        if self.internal_reference:
            return self._ref_theta.evaluate(t), self._ref_psi.evaluate(t)
        return ((self.theta_ref, self.theta_ref_dot, self.theta_ref_ddot),
                (self.psi_ref, self.psi_ref_dot, self.psi_ref_ddot))

    def _evaluate(self, t: float, h: float = 0.0) -> None:
        """The law at ``t`` from the inputs, its outputs and the state after ``h`` seconds
        (``advance``; ``h`` = 0 at the end of initialisation)."""
        if self.internal_reference:
            ref_theta, ref_psi = self._references(t)
        else:  # _references() and _measured() written out: this runs at every step
            ref_theta = (self.theta_ref, self.theta_ref_dot, self.theta_ref_ddot)
            ref_psi = (self.psi_ref, self.psi_ref_dot, self.psi_ref_ddot)
        attributes = self.__dict__  # the state locals are instance attributes (GuardedSlave)
        out, state = self._controller.step((self.theta, self.psi, self.theta_dot, self.psi_dot),
                                           ref_theta, ref_psi, self._state_fetch(attributes), h)
        (self.Vp, self.Vy, self.s_theta, self.s_psi, self.e_theta, self.e_psi,
         _vp_demand, _vy_demand) = out
        self._state_store(attributes, state)

    advance = _evaluate
    """doStep's work (GuardedSlave.advance) is :meth:`_evaluate` (which returns None: no
    problem), without a call in between; a subclass's own ``_evaluate`` takes its place
    (``__init_subclass__``) unless the subclass defines its own ``advance``."""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "advance" not in cls.__dict__:
            cls.advance = cls._evaluate
