"""Drive the project's FMUs through FMPy's :class:`fmpy.fmi2.FMU2Slave` (test helpers).

:class:`BuiltFMU` is one built and extracted FMU, :class:`FMUInstance` one instance of it with
its own logger (every message the FMU sends is kept in ``messages``), and
:class:`ClosedLoop` a minimal fixed-step master for one plant and one controller:

* ``gauss-seidel`` (the project's scheme, and :func:`fmu_src.simulation.simulate_closed_loop`'s):
  at t_k = k*h the controller gets the plant outputs y(t_k) and the references at t_k, does its
  step, and the plant is stepped over [t_k, t_k + h] with the voltages just computed.
* ``jacobi`` (what libcosim's fixed-step algorithm does): both FMUs step from the values
  present at t_k, so the plant holds the voltages the controller computed at t_{k-1}
  (at k = 0 those of the controller's initialisation).

Instances are freed with ``fmi2FreeInstance`` only: the shared library stays loaded, since
unloading one pythonfmu library while other pythonfmu instances live is unsafe (all
pythonfmu FMUs of a process share its one interpreter, and pythonfmu 0.7 makes no promise
for the others' instances when one library goes).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from fmu_src.control import GAIN_NAMES, IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.device.udp import TOKEN_ENV
from fmu_src.parameters import PlantParameters
from fmu_src.plant import initial_state
from fmu_src.reference import Sinusoid
from fmu_src.unit import Aero2Unit

PLANT_OUTPUTS = ("theta", "psi", "theta_dot", "psi_dot")
CONTROLLER_OUTPUTS = ("Vp", "Vy", "s_theta", "s_psi", "e_theta", "e_psi")
CONTROLLER_STATE = ("e_int_theta", "e_int_psi")
RECORDED = ("time", *PLANT_OUTPUTS, *CONTROLLER_OUTPUTS, *CONTROLLER_STATE, "dVp", "dVy")
"""Row k: plant outputs at t_k, the controller outputs of its step at t_k, its error integral
after that step, and the disturbance applied over [t_k, t_k + h]."""

FMI_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

WATCHDOG = 0.1
"""s, the watchdog timeout of the HIL tests (slave and emulator)."""
SCHEDULING_SLACK = 0.1
"""s beyond a watchdog timeout that a safety reaction may take on this shared 2-core VM
(a tick of the emulator, and the process pauses of up to tens of ms seen in
benchmarks/hil_loop.py); measured reactions are printed, and stay within 2 ms of the
timeout on a quiet machine."""


@dataclass
class BuiltFMU:
    """A built FMU, extracted once, with its variables by name."""

    path: Path
    unzip_dir: Path
    model_description: Any
    variables: dict[str, Any]

    @classmethod
    def load(cls, path: Path | str, unzip_dir: Path | str) -> "BuiltFMU":
        """Read the model description of ``path`` and extract it into ``unzip_dir``."""
        md = read_model_description(str(path))
        extract(str(path), unzipdir=str(unzip_dir))
        return cls(Path(path), Path(unzip_dir), md, {v.name: v for v in md.modelVariables})

    def vr(self, name: str) -> int:
        """Value reference of variable ``name``."""
        return self.variables[name].valueReference


class FMUInstance:
    """One FMI 2.0 co-simulation instance of a :class:`BuiltFMU`, with a logger of its own.

    Parameters
    ----------
    fmu : BuiltFMU
        The FMU.
    instance_name : str
        Name given to fmi2Instantiate (the slave prefixes its messages with it).
    logging_on : bool
        ``loggingOn`` of fmi2Instantiate (pythonfmu forwards messages only when true).
    """

    def __init__(self, fmu: BuiltFMU, instance_name: str, logging_on: bool = True) -> None:
        self.fmu = fmu
        self.name = instance_name
        self.messages: list[tuple[int, str, str]] = []
        """(status, category, message) of every logger call."""

        def logger(_env, _name, status, category, message):
            self.messages.append((int(status), (category or b"").decode(errors="replace"),
                                  (message or b"").decode(errors="replace")))

        # Keep the ctypes callbacks alive as long as the instance.
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        md = fmu.model_description
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu.unzip_dir),
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        self._freed = False

    # --- values ---------------------------------------------------------------------
    def set(self, **values: Any) -> None:
        """Set variables by name, with the setter of each variable's type."""
        for name, value in values.items():
            var = self.fmu.variables[name]
            if var.type == "Real":
                self.slave.setReal([var.valueReference], [float(value)])
            elif var.type == "Integer":
                self.slave.setInteger([var.valueReference], [int(value)])
            elif var.type == "Boolean":
                self.slave.setBoolean([var.valueReference], [bool(value)])
            else:  # pragma: no cover - the project has no other types
                raise TypeError(f"{name}: unsupported type {var.type}")

    def set_parameters(self, params: PlantParameters) -> None:
        """Set every plant parameter (plant FMU) or model parameter (controller FMU)."""
        self.set(**params.as_dict())

    def get(self, *names: str) -> list[float]:
        """Real values by name."""
        return self.slave.getReal([self.fmu.vr(n) for n in names])

    # --- life cycle -----------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, **values: Any) -> None:
        """Set ``values``, then setupExperiment, enter and exit initialisation mode."""
        self.set(**values)
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep; raises :class:`FMICallException` on discard, error or fatal."""
        self.slave.doStep(t, h)

    def errors(self) -> list[str]:
        """Messages logged with status error or worse."""
        return [m for status, _c, m in self.messages if status >= 3]

    def free(self) -> None:
        """Terminate (status ignored) and free the instance; the library stays loaded."""
        if self._freed:
            return
        try:
            self.slave.terminate()
        except FMICallException:
            pass
        self.slave.fmi2FreeInstance(self.slave.component)
        self._freed = True


def status_of(exc: FMICallException) -> str:
    """The FMI status name of a failed call."""
    return FMI_STATUS[exc.status] if 0 <= exc.status < len(FMI_STATUS) else "illegal"


@dataclass
class ClosedLoop:
    """Plant and controller FMU instances stepped in turn with communication step ``h``.

    ``reference_theta``/``reference_psi`` are fed to the controller's reference inputs at
    every t_k (leave them None when the controller runs ``internal_reference``).
    ``disturbance`` holds (dVp, dVy) per step, applied to the plant's disturbance inputs.
    """

    plant: FMUInstance
    controller: FMUInstance
    h: float
    reference_theta: Sinusoid | None = None
    reference_psi: Sinusoid | None = None
    scheme: str = "gauss-seidel"
    disturbance: np.ndarray | None = None
    k: int = 0
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.scheme not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"unknown scheme {self.scheme!r}")
        p, c = self.plant.fmu, self.controller.fmu
        self._plant_out = [p.vr(n) for n in PLANT_OUTPUTS]
        self._ctrl_in = [c.vr(n) for n in PLANT_OUTPUTS]
        self._ctrl_ref = [c.vr(n) for n in ("theta_ref", "theta_ref_dot", "theta_ref_ddot",
                                            "psi_ref", "psi_ref_dot", "psi_ref_ddot")]
        self._ctrl_out = [c.vr(n) for n in (*CONTROLLER_OUTPUTS, *CONTROLLER_STATE)]
        self._plant_in = [p.vr(n) for n in ("Vp", "Vy", "dVp", "dVy")]

    def _disturbance(self, k: int) -> tuple[float, float]:
        d = self.disturbance
        if d is None or k >= len(d):
            return 0.0, 0.0
        return float(d[k, 0]), float(d[k, 1])

    def step(self) -> tuple[float, ...]:
        """One communication step from t_k = k*h; returns (and keeps) its row of RECORDED."""
        k, h = self.k, self.h
        t = k * h
        plant, ctrl = self.plant.slave, self.controller.slave
        y = plant.getReal(self._plant_out)
        if self.reference_theta is not None or self.reference_psi is not None:
            rt = (self.reference_theta or Sinusoid()).evaluate(t)
            rp = (self.reference_psi or Sinusoid()).evaluate(t)
            ctrl.setReal(self._ctrl_ref, [*rt, *rp])
        ctrl.setReal(self._ctrl_in, y)
        d_p, d_y = self._disturbance(k)
        if self.scheme == "jacobi":
            held = ctrl.getReal(self._ctrl_out)  # outputs from the previous step
            plant.setReal(self._plant_in, [held[0], held[1], d_p, d_y])
            ctrl.doStep(t, h)
            plant.doStep(t, h)
            u = ctrl.getReal(self._ctrl_out)
        else:
            ctrl.doStep(t, h)
            u = ctrl.getReal(self._ctrl_out)
            plant.setReal(self._plant_in, [u[0], u[1], d_p, d_y])
            plant.doStep(t, h)
        row = (t, *y, *u, d_p, d_y)
        self.rows.append(row)
        self.k += 1
        return row

    def run(self, steps: int) -> dict[str, np.ndarray]:
        """``steps`` more steps; returns the columns of those steps only."""
        new = [self.step() for _ in range(steps)]
        return columns(new)

    def result(self) -> dict[str, np.ndarray]:
        """All rows so far, by column name."""
        return columns(self.rows)


def columns(rows: list[tuple[float, ...]]) -> dict[str, np.ndarray]:
    """Rows of :data:`RECORDED` as one array per name."""
    array = np.asarray(rows, dtype=float).reshape(len(rows), len(RECORDED))
    return {name: array[:, i] for i, name in enumerate(RECORDED)}




def make_loop(plant_fmu: BuiltFMU, controller_fmu: BuiltFMU, params: PlantParameters, h: float,
              *, name: str = "", gains=None, x0=(0.0, 0.0, 0.0, 0.0),
              reference_theta: Sinusoid | None = None, reference_psi: Sinusoid | None = None,
              internal_reference: bool = False, scheme: str = "gauss-seidel",
              disturbance: np.ndarray | None = None, model: PlantParameters | None = None,
              ) -> ClosedLoop:
    """Instantiate and initialise one plant and one controller for a closed loop.

    The plant gets ``params`` and the initial state ``x0``; the controller gets ``model``
    (default ``params``) as its model, ``gains`` (default :class:`IPBSMCGains`(): always set
    explicitly, so the FMU's built-in start values do not matter) and, with
    ``internal_reference``, the sinusoids as its internal references (then no reference is
    fed through its inputs).
    """
    plant = FMUInstance(plant_fmu, f"plant{name}")
    controller = FMUInstance(controller_fmu, f"controller{name}")
    plant.set_parameters(params)
    plant.initialize(theta_0=x0[0], psi_0=x0[1], theta_dot_0=x0[2], psi_dot_0=x0[3])
    controller.set_parameters(model or params)
    gains = gains or IPBSMCGains()
    controller.set(**{g: getattr(gains, g) for g in GAIN_NAMES})
    values: dict[str, Any] = {}
    if internal_reference:
        values["internal_reference"] = True
        for axis, ref in (("theta", reference_theta), ("psi", reference_psi)):
            ref = ref or Sinusoid()
            for f in ("amplitude", "frequency", "phase", "offset"):
                values[f"{axis}_ref_{f}"] = getattr(ref, f)
    # The controller evaluates its law (and starts its integral) at initialisation: give it
    # the initial measurement and, with reference inputs, the references at t0.
    values.update(zip(PLANT_OUTPUTS, plant.get(*PLANT_OUTPUTS)))
    if not internal_reference:
        for axis, ref in (("theta", reference_theta), ("psi", reference_psi)):
            r, r_dot, r_ddot = (ref or Sinusoid()).evaluate(0.0)
            values.update({f"{axis}_ref": r, f"{axis}_ref_dot": r_dot, f"{axis}_ref_ddot": r_ddot})
    controller.initialize(**values)
    if internal_reference:
        reference_theta = reference_psi = None
    return ClosedLoop(plant, controller, h, reference_theta, reference_psi, scheme, disturbance)


def free_loop(loop: ClosedLoop) -> None:
    """Free both instances of ``loop``."""
    loop.controller.free()
    loop.plant.free()


def jacobi_direct(params: PlantParameters, model: PlantParameters, gains: IPBSMCGains,
                  reference_theta, reference_psi, h: float, steps: int,
                  x0=(0.0, 0.0, 0.0, 0.0), first_hold=None) -> dict[str, np.ndarray]:
    """Direct simulation of the Jacobi loop: the plant is driven by the voltages of the
    previous sample; over the first step by the controller's initial output (as libcosim and
    the master hold it), or by ``first_hold`` (V, V) (fmpy.ssp's connectors start at 0).
    Row k: the measurement at t_k and the controller's outputs of its step k."""
    unit = Aero2Unit(params)
    ctrl = IPBSMCController(IPBSMCLaw(model, gains))
    state = initial_state(*x0)
    e_int = ctrl.initial_state(unit.measure(state, 0.0), reference_theta.evaluate(0.0),
                               reference_psi.evaluate(0.0))
    unit.reset()
    held = first_hold
    rows = []
    for k in range(steps):
        t = k * h
        measured = unit.measure(state, t)
        out, e_int = ctrl.step(measured, reference_theta.evaluate(t), reference_psi.evaluate(t),
                               e_int, h)
        held = held or (out.Vp, out.Vy)  # k = 0: the controller's initial output
        state = unit.step(state, t, h, held[0], held[1], 0.0, 0.0)
        rows.append((*measured, out.Vp, out.Vy, out.s_theta, out.s_psi, out.e_theta, out.e_psi))
        held = (out.Vp, out.Vy)
    rows = np.asarray(rows)
    return {name: rows[:, i] for i, name in enumerate((*PLANT_OUTPUTS, *CONTROLLER_OUTPUTS))}


def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b|; NaN or inf anywhere gives inf."""
    diff = np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
    if not np.all(np.isfinite(diff)):
        return math.inf
    return float(diff.max(initial=0.0))


STUB_CONTROLLER = '''
import os
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class {name}(Fmi2Slave):
    """A stand-in controller with IPBSMC's inputs and Vp, Vy = {volts} V out: {doc}"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in ("theta", "psi", "theta_dot", "psi_dot", "theta_ref", "psi_ref",
                     "theta_ref_dot", "psi_ref_dot", "theta_ref_ddot", "psi_ref_ddot"):
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("Vp", "Vy"):
            setattr(self, name, {volts})
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        self.crash = 0.0
        self.register_variable(Real("crash", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
{body}
        return True
'''


def build_stub_controller(folder: Path, name: str, doc: str, do_step_body: str,
                          volts: float = 0.0) -> Path:
    """Build a stand-in controller FMU (for faults the real FMUs never make) into ``folder``;
    ``do_step_body`` is indented Python run at every doStep (``self``, ``os``, ``Fmi2Status``
    and the parameter ``self.crash`` are there)."""
    import sys

    from pythonfmu.builder import FmuBuilder

    module = f"{name.lower()}_stub"
    script = folder / f"{module}.py"
    script.write_text(STUB_CONTROLLER.format(name=name, doc=doc, volts=volts, body=do_step_body))
    fmu = FmuBuilder.build_FMU(script, dest=folder / module)
    sys.modules.pop(module, None)
    return Path(fmu)


def assert_one_line_error(capsys, *needles: str) -> str:
    """The last ``error:`` line on stderr, which must hold every needle; no traceback."""
    err = capsys.readouterr().err.strip()
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert lines, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[-1], lines[-1]
    return lines[-1]


def trust(monkeypatch, emulator) -> bytes:
    """Give this process the session secret of an emulator the test started (as a user who
    started it by hand exports it): the HIL slave and :func:`emulator_token` find it in
    ``$COSIM_EMULATOR_TOKEN``."""
    monkeypatch.setenv(TOKEN_ENV, emulator.token.hex())
    return emulator.token


def emulator_token() -> bytes:
    """The session secret :func:`trust` gave this process."""
    return bytes.fromhex(os.environ[TOKEN_ENV])


def session_nonce(sock) -> bytes:
    """Ask the emulator ``sock`` is connected to for a session (hello) and return the nonce
    of its challenge, as the HIL slave does when it opens."""
    from fmu_src.device import protocol

    for attempt in range(50):
        sock.send(protocol.encode_hello(attempt + 1))
        try:
            while True:
                kind, _, payload = protocol.decode(sock.recv(protocol.MAX_PACKET))
                if kind == protocol.CHALLENGE:
                    return payload[0]
        except TimeoutError:
            continue
    raise AssertionError("the emulator sent no challenge")


_NONCES: dict = {}


def signed(sock, seq: int, vp: float, vy: float, enable: bool = True,
           new_session: bool = False, **flags) -> bytes:
    """A command of ``sock``'s session (its nonce asked for once, or again with
    ``new_session``), signed with the secret :func:`trust` gave this process."""
    from fmu_src.device import protocol

    key = (id(sock), sock.getsockname())
    if key not in _NONCES or new_session:
        _NONCES[key] = session_nonce(sock)
    nonces = _NONCES
    return protocol.encode_command(seq, vp, vy, enable, token=emulator_token(),
                                   nonce=nonces[key], **flags)


def libcosim_execution(ssp_file, names: tuple[str, ...], keep_alive: list):
    """libcosim's execution of the SSP package ``ssp_file`` with a last-value observer, and
    the slave index and the value references by name of each component of ``names``. The
    execution and its observer go to ``keep_alive``: freed while other pythonfmu instances
    live, its libraries would be unloaded (see above)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp_file))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    keep_alive.append((execution, observer))
    index = {name: execution.slave_index_from_instance_name(name) for name in names}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    return execution, observer, index, refs
