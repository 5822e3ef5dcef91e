"""The identification's least-squares problem and its solver.

Output error on short segments (multiple shooting without continuity): the log is cut into
segments of ``segment`` seconds; each is simulated by the twin (:mod:`cosim.logs.twin`,
fmu_src's unit) from the log's state at its start, driven by the log's voltages, and the
simulated angles are compared with the recorded ones in encoder counts. The angles a segment
starts from are the log's, smoothed (:func:`~cosim.logs.twin.local_states`, to a few
hundredths of a count); its two rates are fitted with the parameters (an encoder cannot give
a rate to the 1e-4 rad/s that a second of yaw needs). The rotor lag and the delay run on
through the whole log: the voltages alone drive them. A whole-log open-loop simulation would
be ill-conditioned: the yaw integrates every error, and friction makes it stick or slip by
thresholds.

The simulation steps ``sim_step`` seconds with the log's voltage averaged over each step,
the plant's 2 ms RK4 substeps inside it (the stick-slip resolved as the plant FMU resolves
it), and the fitted delay applied to the log's voltages before the averaging (exact for the
averages). Its Jacobian is a forward difference of :data:`DIFF_STEP` of each parameter's
typical size: small enough for the smooth dynamics, wide enough to average over the
stick-slip events, whose timing the simulation resolves to a fraction of a substep.

:func:`solve` is a Levenberg-Marquardt on that structure: the segments' rates eliminated
block by block (a Schur complement), the damping on the parameters, each segment's rates
kept where a step would make that segment worse. ``scipy.optimize.least_squares`` (trf, one
trust region for everything) stalled on it: at the true parameters of a 60 s log it stopped
at 0.45 / 0.42 counts RMS where this problem's optimum is 0.29 / 0.28 (the rounding), a few
segments whose stick-slip the linearisation misses shrinking the trust region of all.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fmu_src.device.backend import PITCH_COUNTS_PER_REV, YAW_COUNTS_PER_REV
from fmu_src.parameters import PlantParameters, load_parameter_set

from .format import Log
from .free import FREE, SENSOR_SET, START_SET
from .twin import local_states, sample_interval, simulate

SEGMENT = 1.0
"""s per segment."""
SIM_STEP = 0.01
"""s per step of the simulation (the log's voltages averaged over it)."""
DIFF_STEP = 0.03
"""Finite-difference step of each parameter, as a share of its typical size (and of
:data:`RATE_SCALE` for the segments' rates)."""
RATE_SCALE = 0.01
"""rad/s: the scale of a segment's fitted initial rates."""
FTOL = 1e-4
"""The solver stops when a step lowers the cost by less than this share of it."""
MAX_ITERATIONS = 25
"""Jacobians the solver may compute (each costs one simulation per parameter and two)."""


class Problem:
    """The least-squares problem of a log: the scaled parameters and the segments' rates in,
    the simulated minus recorded angles in encoder counts out."""

    def __init__(self, log: Log, names: Sequence[str], segment: float = SEGMENT,
                 sim_step: float = SIM_STEP, start: dict[str, float] | None = None) -> None:
        self.names = tuple(names)
        self.free = [FREE[n] for n in self.names]
        self.scale = np.array([f.typical for f in self.free])
        base = load_parameter_set(START_SET)
        self.base = base.as_dict()
        sensors = load_parameter_set(SENSOR_SET)
        self.counts = (sensors.counts_pitch or PITCH_COUNTS_PER_REV,
                       sensors.counts_yaw or YAW_COUNTS_PER_REV)
        self.resolution = np.array([2 * math.pi / c for c in self.counts])
        start = start or {n: (self.base[n] if self.base[n] != 0 else FREE[n].typical)
                          for n in self.names}
        # Static friction is fitted as its excess over the Coulomb level (Fs >= Fc, or off).
        self.excess_of = {n: f"Fc_{n[3:]}" for n in self.names if n.startswith("Fs_")}
        coordinate = []
        for name in self.names:
            value = start[name]
            if name in self.excess_of:
                coulomb = self.excess_of[name]
                value -= start.get(coulomb, self.base[coulomb])
            coordinate.append(value)
        self.x0 = np.array(coordinate) / self.scale
        self.lower = np.array([0.0 if n in self.excess_of else FREE[n].lower
                               for n in self.names]) / self.scale
        self.upper = np.array([FREE[n].upper for n in self.names]) / self.scale
        self.x0 = np.clip(self.x0, self.lower, self.upper)
        self.start = start

        every = max(1, round(sim_step / log.step))
        rows = np.arange(0, len(log.t), every)
        self.t = log.t[rows]
        self.h = sample_interval(self.t)
        self.recorded = np.column_stack([log["theta"][rows], log["psi"][rows]])
        # The log's voltages as held signals, integrated: a delayed step's average is the
        # difference of this integral at its delayed ends (0 V before the log).
        held = np.diff(log.t, append=log.t[-1] + log.step)
        self.knots = np.append(log.t, log.t[-1] + held[-1])
        self.integrals = [np.concatenate(([0.0], np.cumsum(v * held)))
                          for v in (log["Vp"], log["Vy"])]
        length = max(1, round(segment / (self.t[1] - self.t[0])))
        starts = list(range(0, len(self.t), length))
        if len(starts) > 1 and len(self.t) - starts[-1] < length / 2:
            starts.pop()  # a short tail joins the segment before it
        self.starts = starts
        self.guess = local_states(log.t, log["theta"], log["psi"], rows[starts])
        self.size = len(self.names) + 2 * len(starts)
        """Entries of the scaled vector: the parameters, then each segment's two rates."""
        bounds = [*(2 * s for s in starts), 2 * len(self.t)]
        self.rows = list(zip(bounds, bounds[1:]))
        """Each segment's entries of the residual vector."""
        self.evaluations = 0

    def values(self, x: np.ndarray) -> dict[str, float]:
        """The fitted parameters' values of the scaled vector ``x`` (its first entries)."""
        raw = dict(zip(self.names, (x[:len(self.names)] * self.scale).tolist()))
        return {n: (raw.get(self.excess_of[n], self.base[self.excess_of[n]]) + v
                    if n in self.excess_of else v) for n, v in raw.items()}

    def parameters(self, values: dict[str, float]) -> PlantParameters:
        """The start set with ``values``: the identified plant (its sensors the Aero 2's)."""
        sensors = load_parameter_set(SENSOR_SET)
        return load_parameter_set(START_SET).with_values(
            **values, counts_pitch=sensors.counts_pitch, counts_yaw=sensors.counts_yaw,
            rate_window=sensors.rate_window)

    def inputs(self, delay: float) -> tuple[np.ndarray, np.ndarray]:
        """Each step's average of the log's voltages ``delay`` s late, V (one per sample of
        the grid; the last is never applied)."""
        out = []
        for integral in self.integrals:
            ends = np.interp(self.t - delay, self.knots, integral, left=0.0)
            averages = np.diff(ends) / np.diff(self.t)
            out.append(np.append(averages, averages[-1]))
        return out[0], out[1]

    def simulate(self, x: np.ndarray) -> np.ndarray:
        """The simulated angles (n, 2) of the scaled vector ``x``."""
        self.evaluations += 1
        values = self.values(x)
        delay = values.get("delay_command", self.base["delay_command"])
        exact = {**values, "delay_command": 0.0, "delay_measurement": 0.0, "counts_pitch": 0,
                 "counts_yaw": 0, "rate_window": 0.0, "theta_enc_offset": 0.0,
                 "psi_enc_offset": 0.0}
        params = load_parameter_set(START_SET).with_values(**exact)
        rates = x[len(self.names):].reshape(-1, 2) * RATE_SCALE
        states = np.column_stack([self.guess[:, :2], self.guess[:, 2:] + rates])
        restarts = dict(zip(self.starts, states.tolist()))
        vp, vy = self.inputs(delay)
        return simulate(params, self.t, vp, vy, restarts[0], restarts, step=self.h)[:, :2]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Simulated minus recorded angles in encoder counts, pitch and yaw interleaved."""
        return ((self.simulate(x) - self.recorded) / self.resolution).ravel()


    def jacobian(self, x: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """Forward differences of :meth:`residuals` at ``x`` (``residual`` its value): one
        simulation per parameter, stepped :data:`DIFF_STEP` of its typical size (away from
        its upper bound), and one for each rate of every segment at once (a segment's rates
        act on its own rows alone)."""
        ng = len(self.names)
        jacobian = np.zeros((len(residual), self.size))
        for i in range(ng):
            step = DIFF_STEP if x[i] + DIFF_STEP <= self.upper[i] else -DIFF_STEP
            moved = x.copy()
            moved[i] += step
            jacobian[:, i] = (self.residuals(moved) - residual) / step
        for k in (0, 1):
            moved = x.copy()
            moved[ng + k::2] += DIFF_STEP
            change = (self.residuals(moved) - residual) / DIFF_STEP
            for j, (a, b) in enumerate(self.rows):
                jacobian[a:b, ng + 2 * j + k] = change[a:b]
        return jacobian

    def segment_costs(self, residual: np.ndarray) -> np.ndarray:
        """Each segment's sum of squared residuals."""
        return np.array([residual[a:b] @ residual[a:b] for a, b in self.rows])


@dataclass
class Solution:
    """Where :func:`solve` ended."""

    x: np.ndarray
    """The scaled vector: parameters, then the segments' rates."""
    residual: np.ndarray
    jacobian: np.ndarray
    """At ``x``."""
    iterations: int
    converged: bool
    message: str


def solve(problem: Problem, max_iterations: int = MAX_ITERATIONS) -> Solution:
    """Minimise the sum of squared residuals of ``problem`` from its start (the module
    docstring says how)."""
    ng = len(problem.names)
    x = np.concatenate([problem.x0, np.zeros(problem.size - ng)])
    residual = problem.residuals(x)
    cost = residual @ residual
    jacobian = problem.jacobian(x, residual)
    damping, fresh = 1e-3, True
    message, converged = f"stopped after {max_iterations} Jacobians", False
    iterations = 1
    while True:
        step = _step(problem, jacobian, residual, x, damping)
        trials = [step]
        tried = problem.residuals(x + step)
        worse = problem.segment_costs(tried) > problem.segment_costs(residual)
        if worse.any() and not worse.all():  # keep those segments' rates as they were
            kept = step.copy()
            for j in np.flatnonzero(worse):
                kept[ng + 2 * j:ng + 2 * j + 2] = 0.0
            trials.append(kept)
        results = [tried] + [problem.residuals(x + t) for t in trials[1:]]
        best = min(range(len(trials)), key=lambda i: results[i] @ results[i])
        new_cost = results[best] @ results[best]
        if new_cost < cost:
            x, residual, decrease = x + trials[best], results[best], (cost - new_cost) / cost
            cost, damping, fresh = new_cost, max(damping / 3.0, 1e-9), False
            if decrease < FTOL:
                message, converged = f"the cost fell by less than {FTOL:g} of itself", True
                break
            if iterations >= max_iterations:
                break
            jacobian, fresh = problem.jacobian(x, residual), True
            iterations += 1
        else:
            damping *= 4.0
            if damping > 1e8:
                message, converged = "no step lowers the cost", True
                break
    if not fresh:
        jacobian = problem.jacobian(x, residual)
    return Solution(x, residual, jacobian, iterations, converged, message)


def _step(problem: Problem, jacobian: np.ndarray, residual: np.ndarray, x: np.ndarray,
          damping: float) -> np.ndarray:
    """The damped Gauss-Newton step, the segments' rates eliminated block by block; a
    parameter at a bound that the step would push beyond it is held there."""
    ng = len(problem.names)
    held = np.zeros(ng, dtype=bool)
    for _ in range(2):  # again once, holding the parameters the first pass pushed out
        g_part = jacobian[:, :ng]
        reduced = g_part.T @ g_part
        rhs = g_part.T @ residual
        blocks = []
        for j, (a, b) in enumerate(problem.rows):
            rates = jacobian[a:b, ng + 2 * j:ng + 2 * j + 2]
            own = rates.T @ rates
            own += 1e-12 * max(np.trace(own), 1e-300) * np.eye(2)
            coupling = g_part[a:b].T @ rates
            gradient = rates.T @ residual[a:b]
            inverse = np.linalg.inv(own)
            reduced -= coupling @ inverse @ coupling.T
            rhs -= coupling @ inverse @ gradient
            blocks.append((coupling, inverse, gradient))
        damped = reduced + damping * np.diag(np.diag(reduced))
        free = ~held
        delta = np.zeros(ng)
        from scipy.linalg import solve as linear_solve  # here: 0.3 s of import for --help

        delta[free] = -linear_solve(damped[np.ix_(free, free)], rhs[free], assume_a="sym")
        target = x[:ng] + delta
        pushed = ((target < problem.lower) & (x[:ng] <= problem.lower + 1e-12)) | \
                 ((target > problem.upper) & (x[:ng] >= problem.upper - 1e-12))
        if not (pushed & ~held).any():
            break
        held |= pushed
    delta = np.clip(x[:ng] + delta, problem.lower, problem.upper) - x[:ng]
    rates = [-inverse @ (gradient + coupling.T @ delta) for coupling, inverse, gradient in blocks]
    return np.concatenate([delta, *rates])
