"""An Aero 2 unit as its interface sees it: voltages in, sensor readings out, with the
transport delays between (:mod:`fmu_src.delays`), around the plant (:mod:`fmu_src.plant`)
and its sensors (:mod:`fmu_src.sensing`).

The plant FMU, the real-time emulator and the direct simulation all run this class, so each
of them delays, integrates and measures the same way.
"""
from __future__ import annotations

from .delays import CommandDelay, MeasurementDelay
from .dynamics import State
from .parameters import PlantParameters
from .plant import MAX_SUBSTEP, Aero2Plant
from .sensing import Aero2Sensors

Readings = tuple[float, float, float, float]
"""(theta_enc rad, psi_enc rad, theta_rate rad/s, psi_rate rad/s), what the board reports."""


class Aero2Unit:
    """The plant, its delays and its sensors; the state itself stays the caller's.

    Call :meth:`measure` once per sample and :meth:`step` once per communication step, in
    time order (:meth:`reset` starts again). What the delays and the rate channels remember
    is :attr:`histories`, flat tuples of floats that an FMU saves in its state.

    Parameters
    ----------
    params : PlantParameters
        The physical parameters.
    max_substep : float, optional
        Longest RK4 step inside one communication step, s.
    """

    def __init__(self, params: PlantParameters, max_substep: float = MAX_SUBSTEP) -> None:
        self.params = params
        self.plant = Aero2Plant(params, max_substep)
        self.sensors = Aero2Sensors(params)
        self.commands = CommandDelay(params.delay_command)
        self.measurements = MeasurementDelay(params.delay_measurement)

    def reset(self) -> None:
        """Forget every earlier sample and command (a new run starts)."""
        self.sensors.reset()
        self.commands.reset()
        self.measurements.reset()

    @property
    def histories(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(rate channels', commands', measurements' history): what a saved state needs."""
        return self.sensors.history, self.commands.history, self.measurements.history

    @histories.setter
    def histories(self, value: tuple[tuple[float, ...], ...]) -> None:
        sensors, commands, measurements = value
        self.sensors.history = tuple(sensors)
        self.commands.history = tuple(commands)
        self.measurements.history = tuple(measurements)

    def measure(self, state: State, t: float) -> Readings:
        """What the sensors report at ``t`` (s) of a plant that is in ``state`` at ``t``."""
        return self.sensors.measure(self.measurements.delayed(state, t), t)

    def step(self, state: State, t: float, h: float, Vp: float, Vy: float,
             dVp: float, dVy: float) -> State:
        """The state at ``t + h`` of a plant in ``state`` at ``t``: the voltages ``Vp``,
        ``Vy`` (V) are sent at ``t`` and reach the rotors after the command delay; the
        matched disturbance ``dVp``, ``dVy`` (V) acts over the step as it is."""
        for duration, vp, vy in self.commands.segments(t, h, Vp, Vy):
            if duration > 0.0:
                state = self.plant.step(state, vp, vy, dVp, dVy, duration)
        return state
