"""pythonfmu slave of the Aero2HIL FMU: the Aero2Plant interface, backed by a device.

It has exactly the plant's inputs and outputs, so it replaces ``Aero2Plant`` in a system.
Each doStep(t, h) waits for the wall-clock deadline start + (k+1) h / real_time_factor,
then writes the limited voltages and reads the sensors in one exchange (the Quanser
"read-write" of a sampled loop: what the controller computed from sample k is applied at
tick k+1, one step of actuation delay), and converts counts to radians.

Safety: the voltages are clamped to ±V_max (at most 24 V) here, whatever the controller
asks, and again by the backend; on terminate, on any error, on reset and at interpreter exit
the device gets 0 V, motors disabled, and is closed.
"""
from __future__ import annotations

import atexit
import functools
import gc
import weakref

from fmu_slave.guarded import GuardedSlave
from fmu_slave.plant_interface import PLANT_INPUTS, PLANT_OUTPUTS, true_outputs
from fmu_slave.variables import (POSITIVE, Var, choice_parameter, local, parameter,
                                 string_parameter)
from fmu_src.device.backend import HARDWARE_V_MAX, Backend, DeviceError, clamp_voltage
from fmu_src.device.pacing import Schedule

BACKENDS = ("emulator", "quanser")
DEADLINE_POLICIES = ("soft", "hard")
BACKEND = choice_parameter("backend", "emulator", BACKENDS, "Device to drive")
DEADLINE_POLICY = choice_parameter("deadline_policy", "soft", DEADLINE_POLICIES,
                                   "A missed deadline stops the run (hard) or is counted (soft)")
REPLY_FRACTION = 0.5
"""Share of the period an exchange may wait for its reply before the packet counts lost."""
MISS_FRACTION = 0.25
"""A step whose exchange starts later than this share of the period after its deadline has
missed the deadline (the loop overran, or the process was paused)."""

_OPEN_DEVICES: list[Backend] = []
"""Devices open in this process; all are stopped at interpreter exit."""


def _stop_all_devices() -> None:
    for device in list(_OPEN_DEVICES):
        device.safe_stop()
    _OPEN_DEVICES.clear()


atexit.register(_stop_all_devices)

_FMU_INSTANCE: weakref.ref | None = None
"""The instance an FMI host instantiated in this process (its model description says
canBeInstantiatedOnlyOncePerProcess: one device, one owner)."""


def _refuse_a_second_instance(instance_name: str) -> None:
    # Raised from __init__: pythonfmu's fmi2Instantiate then returns NULL, with the
    # message, and constructs nothing (a slave that logs an error is still an instance).
    first = _FMU_INSTANCE() if _FMU_INSTANCE is not None else None
    if first is not None:
        gc.collect()  # a freed instance caught in a reference cycle is not the owner
        first = _FMU_INSTANCE()
    if first is not None:
        raise RuntimeError(
            f"{instance_name}: fmi2Instantiate refused: Aero2HIL can be instantiated only "
            f"once per process (canBeInstantiatedOnlyOncePerProcess) and instance "
            f"{first.instance_name!r} lives; free it first")


def make_backend(kind: str, address: str, watchdog_timeout: float, v_max: float,
                 zero_encoders: bool, period: float, token: str = "") -> Backend:
    """The backend of ``kind`` (imported lazily: the Quanser one needs the Quanser SDK);
    ``token`` is the emulator's session secret in hex ("": found by
    :func:`fmu_src.device.udp.find_token`)."""
    if kind == "emulator":
        from fmu_src.device.udp import EmulatorBackend, find_token
        return EmulatorBackend(address, watchdog_timeout, v_max, zero_encoders,
                               reply_timeout=REPLY_FRACTION * period,
                               token=find_token(address, token))
    from fmu_src.device.quanser import QuanserBackend
    return QuanserBackend(address, watchdog_timeout, v_max, zero_encoders)


def _stopping_on_escape(method):
    """``method`` that stops the device before any exception escapes into the host (a
    KeyboardInterrupt can land in any FMI call: pythonfmu runs in the host's interpreter)."""
    @functools.wraps(method)
    def guarded(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            self._stop_device()
            raise
    return guarded


class Aero2HIL(GuardedSlave):
    """A Quanser Aero 2 (or the project's emulator of it) in the loop, in real time."""

    description = ("Hardware in the loop: the Aero2Plant interface driving a Quanser Aero 2 "
                   "or the project's UDP emulator in real time")
    author = "IPBSMC Aero 2 project"
    license = "MIT"
    version = "0.1.0"

    VARIABLES: tuple[Var, ...] = (
        *PLANT_INPUTS,
        *PLANT_OUTPUTS,
        *true_outputs("on a device, its measurements (its true state cannot be observed)"),
        BACKEND,
        string_parameter("token", "",
                         "Emulator's session secret, hex (empty: $COSIM_EMULATOR_TOKEN, else "
                         "the token file the emulator wrote for its port)"),
        string_parameter("address", "",
                         "Device address: emulator host:port (default 127.0.0.1:18960); "
                         "Quanser board id (default '0', QLabs: '0@tcpip://localhost:18950')"),
        parameter("watchdog_timeout", 0.1, "s",
                  "Without a reply for this long the device is lost (and its watchdog zeroes "
                  "the motors)", check=POSITIVE),
        DEADLINE_POLICY,
        parameter("real_time_factor", 1.0, "1", "Simulated seconds per wall-clock second",
                  check=POSITIVE),
        parameter("V_max", HARDWARE_V_MAX, "V", "Motor voltage limit (at most 24 V)",
                  check=(lambda v: 0 < v <= HARDWARE_V_MAX, f"in (0, {HARDWARE_V_MAX:g}] V")),
        parameter("zero_encoders", True, None, "Zero the encoders when the run starts",
                  check=(lambda v: True, "a boolean"), kind="Boolean"),
        local("lateness", "Real", "s", "How late the last exchange started after its deadline"),
        local("round_trip", "Real", "s", "Duration of the last exchange (write and read)"),
        local("missed_deadlines", "Integer", None,
              "Steps whose exchange started more than a quarter period after the deadline"),
        local("lost_packets", "Integer", None, "Exchanges with no reply in time"),
        local("late_packets", "Integer", None, "Replies that came after their exchange gave up"),
        local("device_time", "Real", "s", "Device clock of the last sample (nan: none)"),
    )

    def __init__(self, **kwargs):
        # Only an FMI host's instantiation passes the resources folder; an in-process slave
        # (tests, tools) meets the one-device rule at exitInitializationMode instead.
        global _FMU_INSTANCE
        if kwargs.get("resources"):
            _refuse_a_second_instance(kwargs.get("instance_name", "Aero2HIL"))
        super().__init__(**kwargs)
        if kwargs.get("resources"):
            _FMU_INSTANCE = weakref.ref(self)
        self._device: Backend | None = None
        self._backend = BACKEND.name_of(self.backend)  # the name, for messages
        self._schedule: Schedule | None = None
        self._step: float | None = None
        self._steps_done = 0

    # --- device -----------------------------------------------------------------------
    def _stop_device(self) -> None:
        # Forget the device only once it is stopped: an interruption inside safe_stop leaves
        # it registered, so terminate or the exit hook stops it again.
        device = self._device
        if device is not None:
            device.safe_stop()
            self._device = None
            if device in _OPEN_DEVICES:
                _OPEN_DEVICES.remove(device)

    def _take(self, reading) -> None:
        self.theta, self.psi, self.theta_dot, self.psi_dot = reading.angles()
        self.theta_true, self.psi_true = self.theta, self.psi
        self.theta_dot_true, self.psi_dot_true = self.theta_dot, self.psi_dot
        self.device_time = reading.timestamp

    def configure(self) -> str | None:
        if _OPEN_DEVICES:
            return ("another Aero2HIL instance in this process holds a device: one instance "
                    "per process")
        try:
            # The real period is known at the first doStep; until then a 2 ms guess bounds the
            # reply wait of the first sample.
            self._backend = BACKEND.name_of(self.backend)
            device = make_backend(self._backend, self.address, self.watchdog_timeout,
                                  self.V_max, self.zero_encoders, 0.002, self.token)
            device.open()
        except DeviceError as exc:
            return f"{self._backend} device: {exc}"
        self._device = device
        _OPEN_DEVICES.append(device)
        try:
            reading = device.exchange(0.0, 0.0, enable=False)
        except DeviceError as exc:
            self._stop_device()
            return f"{self._backend} device: {exc}"
        if reading is not None:
            self._take(reading)
        return None

    # --- stepping ---------------------------------------------------------------------
    def advance(self, t: float, h: float) -> str | None:
        # An exception here (Ctrl-C lands here while waiting) stops the device before it is
        # reported: GuardedSlave.do_step reports an Exception (report_error stops the
        # device) and a KeyboardInterrupt (interrupted() stops it), and anything else that
        # escapes meets _stopping_on_escape.
        device = self._device
        if device is None:
            return "the device is closed"
        if self._step is None:
            self._step = h
            period = h / self.real_time_factor
            if hasattr(device, "reply_timeout"):
                device.reply_timeout = REPLY_FRACTION * period
            self._schedule = Schedule(period)
        elif abs(h - self._step) > 1e-9 * self._step:
            self._stop_device()
            return (f"step {h!r} s: this FMU runs at a fixed communication step, "
                    f"{self._step!r} s since the first step")
        _, self.lateness = self._schedule.wait(self._steps_done + 1)
        if self.lateness > MISS_FRACTION * self._schedule.period:
            self.missed_deadlines += 1
            if DEADLINE_POLICY.name_of(self.deadline_policy) == "hard":
                self._stop_device()
                return (f"deadline missed by {self.lateness * 1e3:.3f} ms (more than "
                        f"{MISS_FRACTION:g} of the period; deadline_policy = hard): motors stopped")
        v_max = self.V_max
        Vp = clamp_voltage(clamp_voltage(self.Vp, v_max) + self.dVp, v_max)
        Vy = clamp_voltage(clamp_voltage(self.Vy, v_max) + self.dVy, v_max)
        try:
            reading = device.exchange(Vp, Vy)
        except DeviceError as exc:
            self._stop_device()
            return f"{self._backend} device: {exc}; motors stopped"
        if reading is not None:
            self._take(reading)
        self.round_trip = device.round_trip()
        self.lost_packets = device.stats.lost
        self.late_packets = device.stats.late
        self._steps_done += 1
        return None

    def report_error(self, message: str) -> None:
        # Any rejected value or failure: no motor stays driven while the fault is reported.
        self._stop_device()
        super().report_error(message)

    def shutdown(self) -> None:
        self._stop_device()

    def interrupted(self) -> None:
        self._stop_device()

    def __del__(self) -> None:
        # pythonfmu's reset drops this instance for a new one: release the device with it.
        if getattr(self, "_device", None) is not None:
            self._stop_device()


for _entry in ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
               "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
               "set_real", "set_integer", "set_boolean", "set_string"):
    setattr(Aero2HIL, _entry, _stopping_on_escape(getattr(Aero2HIL, _entry)))
