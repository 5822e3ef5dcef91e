"""A pythonfmu slave base class that checks what it is given and never raises into the host.

pythonfmu turns any Python exception inside an FMI call into fmi2Fatal with a bare repr, and
accepts anything it is given (an output, a NaN, a fixed parameter after initialisation, a
doStep at the wrong time). This base class does the checking once for every slave:

Call sequence (FMI 2.0 co-simulation, as the importer drives it)::

    instantiate -> [set parameters/inputs] -> setupExperiment(t0)
    -> enterInitializationMode -> [set] -> exitInitializationMode   # configure() runs here
    -> { set inputs -> doStep(t, h) -> get outputs }*                # advance() runs here
    -> terminate                                                     # shutdown() runs here

A rejected value (wrong causality, failed check, unknown value reference) or a call out of
that sequence is logged with status fmi2Error and a message that names the variable and the
value (or the call and the mode); the value is not taken and the instance is faulty from then
on: enterInitializationMode and exitInitializationMode say so (the slave is not configured
from values the host was told are wrong) and doStep is refused. fmi2Terminate is allowed
once, after initialisation or after an error.
pythonfmu itself answers fmi2OK for such a call (fmi2Discard for the refused doStep): the
FMU's native loader (``cosim/fmus/loader.c``) returns the logged status from the call that
logged it. An exception from the subclass is logged the same way, never raised. ``reset``
builds a fresh instance (pythonfmu does that), which clears a fault.
"""
from __future__ import annotations

import math
import traceback
import weakref
from functools import partial
from typing import Any, ClassVar
from xml.etree.ElementTree import Element

from pythonfmu import DefaultExperiment, Fmi2Slave
from pythonfmu.enums import Fmi2Status

from .accessors import Accessors, Fetch, Store, fetch_function, store_function
from .interrupts import ENTRY_POINTS, SELF_GUARDED, interruptible
from .loader_link import offer_to_loader
from .state import SavedStates
from .model_description import complete_model_description
from .variables import FINITE, Var

_isfinite = math.isfinite  # module globals: the step loop's calls look them up, not math's attributes
_INF = math.inf

TIME_TOLERANCE = 1e-9
"""Relative tolerance of the doStep time check (masters compute t0 + k*h or accumulate)."""


def _get_attribute(owner: weakref.ref, name: str) -> Any:
    return getattr(owner(), name)


def _set_attribute(owner: weakref.ref, name: str, value: Any) -> None:
    setattr(owner(), name, value)


class GuardedSlave(SavedStates, Fmi2Slave):
    """Base of the project's slaves. Subclasses set :attr:`VARIABLES` and implement
    :meth:`configure` and :meth:`advance`."""

    VARIABLES: ClassVar[tuple[Var, ...]] = ()
    OUTPUT_DEPENDENCIES: ClassVar[dict[str, tuple[str, ...]]] = {}
    """Output name -> the inputs it depends on directly (default: none, no feedthrough)."""
    INITIAL_DEPENDENCIES: ClassVar[dict[str, tuple[str, ...]]] = {}
    """Output name -> what its initial value depends on (absent: everything)."""
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=30.0, step_size=0.002)
    """Written to every FMU's model description: the shipped scenarios' 30 s at the Aero 2's
    2 ms (500 Hz), which a tool takes when it is not told otherwise (the controllers'
    behaviour depends on the step; OMSimulator's default is 1 ms, fmpy's stop time 1 s)."""
    EXTRA_STATE: ClassVar[tuple[str, ...]] = ("_time",)
    """Attributes that are not FMU variables but belong in a saved FMU state."""
    _instances: ClassVar[weakref.WeakSet] = weakref.WeakSet()
    """The live instances of the class (set per subclass)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._fault: str | None = None
        self._phase = "instantiated"
        self._time = 0.0
        self._by_vr: dict[int, Var] = {}
        self._names_by_kind: dict[str, dict[int, str]] = {"Real": {}, "Integer": {}, "Boolean": {},
                                                            "String": {}}
        # pythonfmu's default getters and setters are closures over the slave: a reference
        # cycle that keeps a reset or freed instance (and what it holds) alive until the
        # garbage collector runs. Through a weak reference, dropping it releases it at once.
        owner = weakref.ref(self)
        for var in self.VARIABLES:
            setattr(self, var.name, var.start)
            registered = var.to_pythonfmu()
            registered.getter = partial(_get_attribute, owner, var.name)
            registered.setter = partial(_set_attribute, owner, var.name)
            self.register_variable(registered)
        for vr, registered in self.vars.items():
            var = next(v for v in self.VARIABLES if v.name == registered.name)
            self._by_vr[vr] = var
            self._names_by_kind[var.kind][vr] = var.name
        self._settable = {vr: var for vr, var in self._by_vr.items()
                          if var.causality in ("input", "parameter")}
        # Inputs whose only check is finiteness: what the master sets at every step.
        self._plain_real_inputs = {vr: var.name for vr, var in self._settable.items()
                                   if var.kind == "Real" and var.causality == "input"
                                   and var.check is FINITE}
        # The step loop sets and gets the same value references at every step: the last
        # list of plain inputs set and of Reals got in step mode, with their accessors.
        self._stores, self._fetches = Accessors(store_function), Accessors(fetch_function)
        self._set_vrs: list[int] | None = None
        self._store_inputs: Store | None = None
        self._get_vrs: list[int] | None = None
        self._fetch_reals: Fetch | None = None
        type(self)._instances.add(self)
        offer_to_loader(self, self.resources)

    # --- hooks for subclasses -----------------------------------------------------------
    def configure(self) -> str | None:
        """Check the parameters together and build the model; return a problem or None."""
        return None

    def advance(self, t: float, h: float) -> str | None:
        """Advance from ``t`` by ``h`` seconds; return a problem (the step is discarded) or None."""
        raise NotImplementedError

    def shutdown(self) -> None:
        """Release what the slave holds (called on terminate)."""

    def refresh(self) -> None:
        """Rebuild what depends on variables that changed after initialisation (a tunable
        parameter set in step mode, or an FMU state restored)."""

    def interrupted(self) -> None:
        """Ctrl-C arrived inside an FMI call (the error is reported after this returns)."""

    def initial_outputs(self) -> None:
        """Set the outputs from the parameters while in initialisation mode (called before
        each getReal there: importers such as libcosim read the InitialUnknowns then)."""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls._instances = weakref.WeakSet()  # of this class only, not of its subclasses
        for name in ENTRY_POINTS:  # a subclass's own FMI calls are guarded the same way
            if name in cls.__dict__:
                setattr(cls, name, interruptible(name, cls.__dict__[name]))

    # --- reporting ----------------------------------------------------------------------
    def report_error(self, message: str) -> None:
        """Log ``message`` with status fmi2Error and remember it as the slave's fault."""
        full = f"{self.instance_name}: {message}"
        self.log(full, Fmi2Status.error)
        if self._fault is None:
            self._fault = full

    def _interrupted(self, call: str, answer: Any) -> Any:
        # Ctrl-C inside FMI call ``call``: stop what must stop, report it, return ``answer``.
        self.interrupted()
        self.report_error(f"{call}: interrupted (Ctrl-C)")
        return answer

    def _report_exception(self, where: str, exc: BaseException) -> None:
        frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        place = f" ({frame.filename.rsplit('/', 1)[-1]}:{frame.lineno})" if frame else ""
        self.report_error(f"{where} failed: {type(exc).__name__}: {exc}{place}")

    # --- FMI calls ----------------------------------------------------------------------
    def _out_of_sequence(self, call: str, allowed: str) -> bool:
        # FMI 2.0's call sequence: a call in the wrong mode is an error, not ignored.
        if self._phase == allowed:
            return False
        self.report_error(f"{call} called in {self._phase} mode: it is allowed only in "
                          f"{allowed} mode (FMI 2.0 call sequence)")
        return True

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        if self._out_of_sequence("setupExperiment", "instantiated"):
            return
        if not math.isfinite(start_time):
            self.report_error(f"setupExperiment: start time {start_time!r} is not finite")
        self._time = float(start_time)

    def _still_faulty(self, call: str) -> bool:
        # A value rejected before initialisation was not taken, but the instance is faulty
        # from then on (doStep refuses it): the host hears it here, not at the first step.
        if self._fault is None:
            return False
        self.log(f"{self.instance_name}: {call}: an earlier error is pending ({self._fault}); "
                 f"fmi2Reset clears it", Fmi2Status.error)
        return True

    def enter_initialization_mode(self) -> None:
        if not self._out_of_sequence("enterInitializationMode", "instantiated"):
            self._phase = "initialization"
            self._still_faulty("enterInitializationMode")

    def exit_initialization_mode(self) -> None:
        if self._out_of_sequence("exitInitializationMode", "initialization"):
            return
        # Not configured (no model built, no device opened) from values the host was told
        # are wrong: FMI's error state, where terminate, reset and free are what is left.
        if self._still_faulty("exitInitializationMode refused"):
            return
        self._phase = "step"
        try:
            problem = self.configure()
        except Exception as exc:  # noqa: BLE001 - never raise into the host
            self._report_exception("exitInitializationMode", exc)
            return
        if problem:
            self.report_error(problem)

    def do_step(self, current_time: float, step_size: float) -> bool:
        # The step loop's three calls guard themselves (SELF_GUARDED) rather than through
        # interruptible: one Python frame fewer on each call of every step. The checks a
        # good step passes are one condition; _refuse_step says which one failed.
        try:
            now = self._time
            if not (self._fault is None and self._phase == "step" and 0.0 < step_size < _INF
                    and abs(current_time - now) <= TIME_TOLERANCE * max(1.0, abs(now))):
                self._refuse_step(current_time, step_size)
                return False
            try:
                problem = self.advance(current_time, step_size)
            except Exception as exc:  # noqa: BLE001 - never raise into the host
                self._report_exception(f"doStep at t = {current_time:.6g} s", exc)
                return False
            if problem:
                self.report_error(f"doStep at t = {current_time:.6g} s: {problem}")
                return False
            self._time = current_time + step_size
            return True
        except KeyboardInterrupt:
            return self._interrupted("do_step", False)

    def _refuse_step(self, current_time: float, step_size: float) -> None:
        # Report why do_step refused the step (first failed check of do_step's condition).
        if self._fault is not None:
            self.log(f"doStep refused: {self._fault}", Fmi2Status.error)
        elif self._phase == "terminated":
            self.report_error("doStep called after fmi2Terminate: a terminated instance takes "
                              "no more steps (FMI 2.0 state machine; fmi2Reset starts it again)")
        elif self._phase != "step":
            self.report_error("doStep called before exitInitializationMode")
        elif not (step_size > 0.0 and math.isfinite(step_size)):
            self.report_error(f"doStep: step size {step_size!r} s must be positive and finite")
        else:
            self.report_error(f"doStep at t = {current_time!r} s, but the FMU is at "
                              f"t = {self._time!r} s (steps must be contiguous)")

    def terminate(self) -> None:
        # FMI 2.0's state machine allows fmi2Terminate after initialisation (stepComplete,
        # stepFailed) or in the error state, never twice nor before exitInitializationMode.
        if self._phase == "terminated" or (self._phase != "step" and self._fault is None):
            when = ("after fmi2Terminate" if self._phase == "terminated"
                    else f"in {self._phase} mode, before exitInitializationMode")
            self.report_error(f"fmi2Terminate called {when}: it is allowed only once, after "
                              f"initialisation or after an error (FMI 2.0 state machine)")
            return
        try:
            self.shutdown()
        except Exception as exc:  # noqa: BLE001
            self._report_exception("terminate", exc)
        self._phase = "terminated"

    # --- getters and setters: one dict lookup per value, no lambdas -------------------
    def _get(self, kind: str, vrs: list[int], default: Any) -> list[Any]:
        names = self._names_by_kind[kind]
        attributes = self.__dict__  # every variable is an instance attribute (__init__)
        try:
            return [attributes[names[vr]] for vr in vrs]
        except KeyError:
            values = []
            for vr in vrs:
                if vr in names:
                    values.append(getattr(self, names[vr]))
                else:
                    self.log(f"{self.instance_name}: get{kind}: {self._describe_vr(vr, kind)}",
                             Fmi2Status.error)
                    values.append(default)
            return values

    def _set(self, kind: str, vrs: list[int], values: list[Any]) -> None:
        for vr, value in zip(vrs, values):
            var = self._settable.get(vr)
            if var is None or var.kind != kind:
                self.report_error(f"set{kind}: {self._describe_vr(vr, kind)}")
                continue
            if var.variability == "fixed" and self._phase not in ("instantiated", "initialization"):
                self.report_error(f"{var.name} is a fixed parameter: it cannot change after "
                                  f"initialisation (value {value!r} ignored)")
                continue
            test, requirement = var.check
            try:
                accepted = bool(test(value))
            except Exception:  # noqa: BLE001 - a check that cannot run rejects the value
                accepted = False
            if not accepted:
                self.report_error(f"{var.name} = {value!r} rejected: must be {requirement}")
                continue
            setattr(self, var.name, value)
            if var.variability == "tunable" and self._phase == "step":
                self.refresh()

    def _describe_vr(self, vr: int, kind: str) -> str:
        var = self._by_vr.get(vr)
        if var is None:
            return f"unknown value reference {vr} (valid: 0..{len(self._by_vr) - 1})"
        if var.kind != kind:
            return f"value reference {vr} is {var.name}, a {var.kind}, not a {kind}"
        return f"{var.name} is {'an' if var.causality[0] in 'aeiou' else 'a'} {var.causality} and cannot be set"

    def get_real(self, vrs: list[int]) -> list[float]:
        try:
            if vrs == self._get_vrs:  # the list of the previous call in step mode
                return self._fetch_reals(self.__dict__)
            if self._phase == "initialization":
                self.initial_outputs()
            values = self._get("Real", vrs, math.nan)
            names = self._names_by_kind["Real"]
            # Cached only for instance attributes: what the generated fetch reads.
            if self._phase == "step" and all(names.get(vr) in self.__dict__ for vr in vrs):
                self._fetch_reals = self._fetches.get(vrs, names)
                self._get_vrs = list(vrs) if self._fetch_reals else None
            return values
        except KeyboardInterrupt:
            return self._interrupted("get_real", [math.nan] * len(vrs))

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get("Integer", vrs, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get("Boolean", vrs, False)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get("String", vrs, "")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        # The step loop's call: finite values for plain inputs, stored directly. A sum of
        # floats is finite only if each is (inf and nan propagate; an overflow takes the
        # checked path). Anything else goes through _set, which checks and reports value by
        # value (storing a plain input again first does no harm: a non-finite value is
        # never stored here).
        try:
            try:
                if vrs == self._set_vrs and _isfinite(sum(values)):
                    self._store_inputs(self.__dict__, values)  # ValueError: not one per vr
                    return
                names, attributes = self._plain_real_inputs, self.__dict__
                for vr, value in zip(vrs, values):
                    if not _isfinite(value):
                        raise ValueError
                    attributes[names[vr]] = value
                self._store_inputs = self._stores.get(vrs, names)
                self._set_vrs = list(vrs) if self._store_inputs else None
            except (KeyError, TypeError, ValueError):
                self._set("Real", vrs, values)
        except KeyboardInterrupt:
            self._interrupted("set_real", None)

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set("Boolean", vrs, values)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set("String", vrs, values)

    # --- model description ----------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:  # noqa: B006 - pythonfmu's signature
        """pythonfmu's model description completed: units, descriptions, bounds and a
        ModelStructure with Outputs, their dependencies and InitialUnknowns."""
        return complete_model_description(super().to_xml(model_options), self.VARIABLES,
                                          self.OUTPUT_DEPENDENCIES, self.INITIAL_DEPENDENCIES)


for _entry in ENTRY_POINTS:
    if _entry not in SELF_GUARDED:
        setattr(GuardedSlave, _entry, interruptible(_entry, getattr(GuardedSlave, _entry)))
