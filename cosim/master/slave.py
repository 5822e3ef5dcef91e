"""Slaves: what the master steps. :class:`Slave` is the interface; :class:`FMUSlave` runs an
FMI 2.0 co-simulation FMU through FMPy's ctypes bindings.

Call sequence (the master follows it; a slave may rely on it)::

    slave = FMUSlave(path, name)       # load, extract, instantiate
    slave.set_start_values({...})      # parameters and start values, by name
    slave.initialize(t0, t_stop)       # setupExperiment, enter/exitInitializationMode
                                       # (or enter_initialization, set inputs, exit_initialization)
    loop k: slave.set_reals(vrs, values); slave.do_step(t0 + k*h, h); slave.get_reals(vrs, out)
            (or the same three FMI calls from C, through slave.fmi_functions())
    slave.terminate()                  # always, also after a failure
    slave.free()                       # after every slave of the process is terminated

Any failing FMI call raises :class:`~cosim.exceptions.FMUError` naming the slave, the call,
the time and the FMU's own last log message.
"""
from __future__ import annotations

import ctypes
import shutil
import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.exceptions import FMUError
from cosim.master.choices import choices_of, code_of

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


def status_label(status: int) -> str:
    """An fmi2Status as a word."""
    return STATUS[status] if 0 <= status < len(STATUS) else f"illegal status {status}"


STEP_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
"""The FMI functions of a step, in the order :meth:`Slave.fmi_functions` gives them."""


# FMPy's native logger proxy keeps one Python logger per process (the last one installed),
# so every FMU shares one callback struct and messages are routed by instance name.
_LOG_SINKS: dict[str, list[tuple[str, str, str]]] = {}
_CALLBACKS = None


def _shared_callbacks():
    global _CALLBACKS
    if _CALLBACKS is None:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.logging import addLoggerProxy

        def logger(_env, instance, status, category, message):
            sink = _LOG_SINKS.get((instance or b"").decode("utf-8", "replace"))
            if sink is not None:
                sink.append((STATUS[status] if 0 <= status < 6 else str(status),
                             (category or b"").decode("utf-8", "replace"),
                             (message or b"").decode("utf-8", "replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        _CALLBACKS = callbacks
    return _CALLBACKS


def _unique_instance_name(name: str) -> str:
    candidate, n = name, 1
    while candidate in _LOG_SINKS:
        n += 1
        candidate = f"{name}#{n}"
    return candidate


@dataclass(frozen=True)
class VariableInfo:
    """What the master needs to know of one slave variable."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    unit: str | None
    start: Any
    choices: tuple[str, ...] = ()
    """The names of codes 1, 2, ... of a choice parameter (:mod:`cosim.master.choices`)."""


class Slave(ABC):
    """Anything with the FMU step interface (an FMU, the hardware-in-the-loop slave...)."""

    name: str
    variables: dict[str, VariableInfo]

    @abstractmethod
    def set_start_values(self, values: dict[str, Any]) -> None:
        """Set parameters and start values by name (before :meth:`initialize`)."""

    @abstractmethod
    def enter_initialization(self, start_time: float, stop_time: float | None) -> None:
        """Set up the experiment and enter initialisation mode (inputs may be set and
        outputs read there, before :meth:`exit_initialization`)."""

    @abstractmethod
    def exit_initialization(self) -> None:
        """Leave initialisation mode: the slave computes its initial state and outputs."""

    def initialize(self, start_time: float, stop_time: float | None) -> None:
        """Set up the experiment and leave initialisation mode, with the inputs as they are."""
        self.enter_initialization(start_time, stop_time)
        self.exit_initialization()

    @abstractmethod
    def set_reals(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        """Set Real inputs (ctypes arrays of value references and values)."""

    @abstractmethod
    def get_reals(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        """Read Real outputs into ``values``."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` by ``h`` seconds."""

    @abstractmethod
    def terminate(self) -> None:
        """End the simulation (never raises)."""

    def free(self) -> None:
        """Release the slave's resources (never raises)."""

    def fmi_functions(self) -> tuple[int, int, int, int] | None:
        """(component, fmi2SetReal, fmi2DoStep, fmi2GetReal) as addresses, for the native
        step loop (:mod:`cosim.master.native.loop`); None: step this slave from Python."""
        return None

    def step_failed(self, call: str, status: int, t: float) -> Exception:
        """The error to raise when ``call`` returned ``status`` (> fmi2Warning) in the step
        at ``t`` outside the slave's own methods (the native loop)."""
        return FMUError(f"{self.name}: {call} at t = {t:.6g} s returned {status_label(status)}")


_SIZES = tuple(ctypes.c_size_t(n) for n in range(256))
"""size_t arguments for the bare entry points (a Python int would go as a C int)."""


def typed_value(variable: str, kind: str, value: Any, choices: tuple[str, ...] = ()) -> Any:
    """``value`` as an FMI variable of type ``kind`` takes it, or FMUError naming
    ``variable``: the model description's types are the files' (``lambda_theta = true`` used
    to run with 1.0, ``use_sign = -1`` as on, ``counts_pitch = 1.5`` as 1, a 401-digit number
    as a traceback). An Integer with ``choices`` (:mod:`cosim.master.choices`) takes the name
    of one, as its code."""
    where = f"{variable} = {str(value)[:40]!r}"
    if kind == "Integer" and choices and isinstance(value, str):
        try:
            return code_of(variable, value, choices)
        except ValueError as exc:
            raise FMUError(str(exc)) from None
    if kind == "Real" and isinstance(value, int | float) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            raise FMUError(f"{where}: beyond the range of a Real") from None
    if kind in ("Integer", "Enumeration") and isinstance(value, int) \
            and not isinstance(value, bool):
        if -2 ** 31 <= value < 2 ** 31:
            return value
        raise FMUError(f"{where}: beyond the range of an FMI Integer (32 bits)")
    if kind == "Boolean" and isinstance(value, bool):
        return value
    if kind == "String" and isinstance(value, str):
        return value
    if choices:
        raise FMUError(f"{where}: give one of {', '.join(repr(c) for c in choices)}")
    wanted = {"Real": "a number", "Integer": "a whole number", "Enumeration": "a whole number",
              "Boolean": "true or false", "String": "a string"}[kind]
    raise FMUError(f"{where}: the variable is {kind}: give {wanted}")


def _bare(dll, name: str):
    """``name`` of ``dll`` as a function pointer with no argtypes and an int result."""
    function = type(getattr(dll, name))((name, dll))
    function.restype = ctypes.c_int
    return function


def real_array(values) -> ctypes.Array:
    """A ctypes double array holding ``values``."""
    return (ctypes.c_double * len(values))(*values)


def vr_array(vrs) -> ctypes.Array:
    """A ctypes value-reference array holding ``vrs``."""
    return (ctypes.c_uint * len(vrs))(*vrs)


class FMUSlave(Slave):
    """An FMI 2.0 co-simulation FMU run through FMPy.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    name : str
        Instance name (the component name in the system).
    unzip_dir : Path, optional
        An already extracted copy of the FMU to reuse (studies extract once per worker).

    Raises
    ------
    FMUError
        If the file is missing, not an FMU, not a co-simulation FMU, or fails to instantiate.
    """

    def __init__(self, path: str | Path, name: str, unzip_dir: Path | None = None) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.name = name
        self.messages: list[tuple[str, str, str]] = []
        self._time = 0.0
        if not self.path.is_file():
            raise FMUError(f"{self.path}: FMU file not found")
        try:
            md = read_model_description(str(self.path), validate=False)
        except Exception as exc:  # FMPy raises bare exceptions for corrupt archives
            raise FMUError(f"{self.path}: not a readable FMU ({type(exc).__name__}: {exc})") from None
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            raise FMUError(f"{self.path}: needs an FMI 2.0 co-simulation FMU "
                           f"(found FMI {md.fmiVersion}{'' if md.coSimulation else ', no CoSimulation'})")
        self.model_description = md
        choices = choices_of(self.path)
        self.variables = {
            v.name: VariableInfo(v.name, v.valueReference, v.type, v.causality, v.variability,
                                 v.unit or (v.declaredType.unit if v.declaredType else None),
                                 v.start, choices.get(v.name, ()))
            for v in md.modelVariables}
        self._terminated = False
        self._owns_dir = unzip_dir is None
        self.unzip_dir = Path(unzip_dir) if unzip_dir else Path(tempfile.mkdtemp(prefix=f"{name}_"))
        self.instance_name = _unique_instance_name(name)
        _LOG_SINKS[self.instance_name] = self.messages
        self._fmu = None
        try:
            if self._owns_dir:
                extract(str(self.path), str(self.unzip_dir))
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(self.unzip_dir),
                                  modelIdentifier=md.coSimulation.modelIdentifier,
                                  instanceName=self.instance_name)
            self._fmu.instantiate(callbacks=_shared_callbacks(), loggingOn=True)  # pythonfmu drops messages otherwise
        except Exception as exc:
            self._cleanup()
            raise FMUError(f"{self.path}: cannot instantiate {name}: {exc}{self._last_message()}") from None
        dll = self._fmu.dll
        component = self._fmu.component
        self._component = component
        # fmi2SetReal/GetReal as bare function pointers: FMPy's argtypes make ctypes convert
        # every argument on every call (0.6 us of a 2.9 us fmi2GetReal, measured). Without
        # them the arguments must already have their C types: the component as a void
        # pointer, counts as size_t (_SIZES). doStep keeps FMPy's argtypes: its doubles need
        # them (ctypes does not pass a bare Python float).
        self._component_arg = ctypes.c_void_p(component)
        self._set_real = _bare(dll, "fmi2SetReal")
        self._get_real = _bare(dll, "fmi2GetReal")
        self._do_step = dll.fmi2DoStep

    def _last_message(self) -> str:
        # The FMU's own explanation: its last warning or error, else its last message.
        for status, _category, message in reversed(self.messages):
            if status in ("error", "fatal", "discard", "warning"):
                return f": {message}"
        return f": {self.messages[-1][2]}" if self.messages else ""

    def _fail(self, call: str, status: int) -> FMUError:
        return FMUError(f"{self.name} ({self.path.name}): {call} at t = {self._time:.6g} s "
                        f"returned {status_label(status)}{self._last_message()}")

    def step_failed(self, call: str, status: int, t: float) -> FMUError:
        self._time = t
        return self._fail(call, status)

    def fmi_functions(self) -> tuple[int, int, int, int]:
        dll = self._fmu.dll
        return (self._component, *(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                                   for name in STEP_CALLS))

    # --- interface --------------------------------------------------------------------
    def set_start_values(self, values: dict[str, Any]) -> None:
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2String

        setters = {"Real": (self._fmu.fmi2SetReal, fmi2Real),
                   "String": (self._fmu.fmi2SetString, fmi2String),
                   "Integer": (self._fmu.fmi2SetInteger, fmi2Integer),
                   "Enumeration": (self._fmu.fmi2SetInteger, fmi2Integer),
                   "Boolean": (self._fmu.fmi2SetBoolean, fmi2Boolean)}
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise FMUError(f"{self.name} ({self.path.name}) has no variable {name!r}")
            if var.type not in setters:
                raise FMUError(f"{self.name}.{name}: cannot set a {var.type} variable")
            setter, ctype = setters[var.type]
            value = typed_value(f"{self.name}.{name}", var.type, value, var.choices)
            raw = value.encode("utf-8") if var.type == "String" else value
            try:
                setter(self._component, vr_array([var.value_reference]), 1, (ctype * 1)(raw))
            except Exception as exc:  # the FMU's own message, below, says more than FMPy's
                if not self._error_logged():
                    raise FMUError(f"{self.name}: setting {name} = {value!r} failed: {exc}"
                                   f"{self._last_message()}") from None
            if self._error_logged():
                # The FMU's own message names the instance, the value and the rule: say it once.
                explained = self._last_message().removeprefix(": ")
                raise FMUError(explained or f"{self.name}: {name} = {value!r} was rejected")

    def _error_logged(self) -> bool:
        return any(status in ("error", "fatal") for status, _, _ in self.messages)

    def enter_initialization(self, start_time: float, stop_time: float | None) -> None:
        self._time = start_time
        self._terminated = False
        fmu = self._fmu
        self._initializing(lambda: (fmu.setupExperiment(startTime=start_time, stopTime=stop_time),
                                    fmu.enterInitializationMode()))

    def exit_initialization(self) -> None:
        self._initializing(self._fmu.exitInitializationMode)

    def _initializing(self, call) -> None:
        try:
            call()
        except Exception as exc:  # the FMU's own message, below, says more than FMPy's
            if not self._error_logged():
                raise FMUError(f"{self.name}: initialisation failed: {exc}"
                               f"{self._last_message()}") from None
        if self._error_logged():
            raise FMUError(f"{self.name}: initialisation failed{self._last_message()}")

    def set_reals(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        status = self._set_real(self._component_arg, vrs, _SIZES[len(vrs)], values)
        if status > 1:
            raise self._fail("fmi2SetReal", status)

    def get_reals(self, vrs: ctypes.Array, values: ctypes.Array) -> None:
        status = self._get_real(self._component_arg, vrs, _SIZES[len(vrs)], values)
        if status > 1:
            raise self._fail("fmi2GetReal", status)

    def do_step(self, t: float, h: float) -> None:
        self._time = t
        status = self._do_step(self._component, t, h, 1)
        if status > 1:
            raise self._fail("fmi2DoStep", status)

    def get_values(self, names: list[str]) -> dict[str, Any]:
        """Real, Integer and Boolean values by name (slow path, for reports and tests)."""
        getters = {"Real": self._fmu.getReal, "Integer": self._fmu.getInteger,
                   "Boolean": self._fmu.getBoolean}
        values = {}
        for name in names:
            var = self.variables[name]
            try:
                values[name] = getters[var.type]([var.value_reference])[0]
            except Exception as exc:  # FMPy raises its own exception class on a bad status
                raise FMUError(f"{self.name}: reading {name} failed: {exc}{self._last_message()}") from None
        return values

    def reset(self) -> None:
        """Return to the instantiated state (studies reuse one instance per worker)."""
        self.messages.clear()
        self._terminated = False
        try:
            self._fmu.reset()
        except Exception as exc:
            raise FMUError(f"{self.name}: fmi2Reset failed: {exc}{self._last_message()}") from None

    def terminate(self) -> None:
        if self._fmu is None or self._terminated:
            return
        try:
            self._fmu.terminate()
        except Exception:  # noqa: BLE001 - terminate after a fault may fail; nothing to do
            pass
        # Only now: a terminate interrupted (Ctrl-C) is tried again by the caller's cleanup.
        self._terminated = True

    def free(self) -> None:
        self._cleanup()

    def _cleanup(self) -> None:
        if self._fmu is not None:
            try:
                self._fmu.freeInstance()
            except Exception:  # noqa: BLE001
                pass
            self._fmu = None
        _LOG_SINKS.pop(self.instance_name, None)
        if self._owns_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
