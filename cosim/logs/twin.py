"""The twin driven by a log, open loop: :class:`fmu_src.unit.Aero2Unit` (the plant with its
delays and sensors, the code the plant FMU and the emulator run) stepped with the log's
voltages, from a state taken from the log, and restarted from given states at given
samples. :mod:`cosim.logs.replay` and :mod:`cosim.logs.identify` both simulate with it.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fmu_src.parameters import PlantParameters
from fmu_src.plant import MAX_SUBSTEP, initial_state
from fmu_src.unit import Aero2Unit

UNIFORM = 1e-9
"""Relative spread of a log's sample intervals below which its time grid is uniform: the
twin then steps the one interval, as the master does (t_{k+1} - t_k in floating point is
not h to the last bit, and the plant's RK4 would see the difference)."""


def motor_inputs(volts: np.ndarray, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The voltage that reached a motor as the plant's two inputs: the command, limited to
    +-``v_max``, and the rest as the matched disturbance (V). The plant adds them after
    its limit, so it is driven by ``volts`` itself; within the limit the rest is 0 and the
    command is ``volts`` to the bit."""
    command = np.clip(volts, -v_max, v_max)
    return command, volts - command


def sample_interval(t: np.ndarray) -> float | None:
    """The one sample interval of a uniform time grid (s), or None."""
    steps = np.diff(t)
    h = (t[-1] - t[0]) / (len(t) - 1)
    return float(h) if np.all(np.abs(steps - h) <= UNIFORM * h) else None


def simulate(params: PlantParameters, t: np.ndarray, Vp: np.ndarray, Vy: np.ndarray,
             start: Sequence[float], restarts: Mapping[int, Sequence[float]] | None = None,
             max_substep: float = MAX_SUBSTEP, step: float | None = None) -> np.ndarray:
    """What the unit's sensors report at each of ``t`` when driven by the log's voltages.

    Parameters
    ----------
    params : PlantParameters
        The twin (its sensors, delays and every effect included).
    t : array
        Sample times, s, increasing.
    Vp, Vy : array
        The voltages at the motors, V: ``Vp[k]`` is held over [t[k], t[k+1]].
    start : sequence of 4 floats
        (theta rad, psi rad, theta' rad/s, psi' rad/s) at ``t[0]``; the rotors at rest.
    restarts : mapping, optional
        Sample index -> (theta, psi, theta', psi'): the mechanical state is set to it at that
        sample, before its reading (the rotor lag, the delays and the rate channels go on:
        the voltages drive them alone).
    max_substep : float, optional
        Longest RK4 step, s (the plant FMU's by default).
    step : float, optional
        The interval of a uniform grid (s): every step then lasts it exactly; by default
        :func:`sample_interval` decides.

    Returns
    -------
    ndarray
        Shape (len(t), 4): theta_enc rad, psi_enc rad, theta_rate rad/s, psi_rate rad/s.
    """
    unit = Aero2Unit(params, max_substep)
    measure, advance = unit.measure, unit.step
    command_p, rest_p = motor_inputs(np.asarray(Vp, dtype=float), params.V_max)
    command_y, rest_y = motor_inputs(np.asarray(Vy, dtype=float), params.V_max)
    times = np.asarray(t, dtype=float).tolist()
    n = len(times)
    h = step if step is not None else sample_interval(np.asarray(t, dtype=float))
    intervals = [h] * (n - 1) if h is not None else np.diff(t).tolist()
    vp, vy, dp, dy = command_p.tolist(), command_y.tolist(), rest_p.tolist(), rest_y.tolist()
    restarts = dict(restarts or {})
    state = initial_state(*start)
    out = [None] * n
    for k in range(n):
        if k in restarts:
            theta, psi, theta_dot, psi_dot = restarts[k]
            state = (theta, psi, theta_dot, psi_dot, state[4], state[5])
        out[k] = measure(state, times[k])
        if k + 1 < n:
            state = advance(state, times[k], intervals[k], vp[k], vy[k], dp[k], dy[k])
    return np.array(out, dtype=float)


SMOOTHING = 0.1
"""s each side of a sample over which :func:`local_states` fits its quadratic (101 samples
at 500 Hz). Measured on the disturbed lab case's encoders (30 s, every 97th sample) against
the plant's true rates: RMS rate errors of 1.9e-3 / 0.55e-3 rad/s (pitch / yaw), against
6.2e-3 / 1.5e-3 with 0.05 s (quantisation) and 0.9e-3 / 1.6e-3 with 0.2 s (the motion's
curvature); a cubic is worse at either width."""


def local_states(t: np.ndarray, theta: np.ndarray, psi: np.ndarray, indices: Sequence[int],
                 half_window: float = SMOOTHING) -> np.ndarray:
    """The mechanical state at each of ``indices`` from recorded angles alone: a quadratic
    fitted by least squares to each angle over ``half_window`` seconds each side (fewer at
    the log's ends), its value and slope at the sample.

    Returns
    -------
    ndarray
        Shape (len(indices), 4): theta rad, psi rad, theta' rad/s, psi' rad/s.
    """
    t = np.asarray(t, dtype=float)
    out = np.empty((len(indices), 4))
    for row, k in enumerate(indices):
        lo = np.searchsorted(t, t[k] - half_window)
        hi = np.searchsorted(t, t[k] + half_window, side="right")
        x = t[lo:hi] - t[k]
        degree = min(2, len(x) - 1)
        for axis, angle in enumerate((theta, psi)):
            coefficients = np.polyfit(x, angle[lo:hi], degree) if degree > 0 else [angle[k]]
            out[row, axis] = coefficients[-1]
            out[row, axis + 2] = coefficients[-2] if degree > 0 else 0.0
    return out
