"""``python -m cosim identify LOG``: the plant's parameters fitted to a log.

The fit (:mod:`cosim.logs.segments`: output error on short segments, each from the log's
state) starts from the ``aero2`` set; each value comes with its standard error from the
Jacobian at the optimum (:func:`_covariance`) and the fit's residual in encoder counts.
Refused, in one line, rather than numbers: a log too short, an axis or a motor the asked
parameters need without excitation (named), and a parameter the log cannot pin (without
effect, a combination of the others, or a standard error above its typical size).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cosim.exceptions import ConfigError
from fmu_src.parameters import PlantParameters

from .format import Log
from .free import DEFAULT_PARAMETERS, FREE
from .segments import MAX_ITERATIONS, SEGMENT, SIM_STEP, Problem, Solution, solve


MIN_DURATION = 10.0
"""s: the shortest log identified (and at least :data:`MIN_SEGMENTS` segments)."""
MIN_SEGMENTS = 5
MIN_RANGE = 0.05
"""rad an angle must span for its axis to count as excited."""
MIN_VOLTAGE_STD = 0.5
"""V: the standard deviation a motor's voltage must have for it to count as varied."""


@dataclass
class Fit:
    """The identification's result."""

    names: tuple[str, ...]
    values: dict[str, float]
    standard_errors: dict[str, float]
    start: dict[str, float]
    params: PlantParameters
    """The start set with the fitted values."""
    correlations: dict[str, tuple[str, float]]
    """Each parameter's most correlated other one and the correlation."""
    residual_rms_counts: dict[str, float]
    """The fit's RMS residual per axis, in encoder counts (one count's uniform quantisation
    alone gives 1/sqrt(12) = 0.289)."""
    segments: int
    sim_step: float
    evaluations: int
    message: str
    notes: list[str] = field(default_factory=list)


def check_log(log: Log, names: Sequence[str], segment: float = SEGMENT) -> None:
    """Refuse, in one line, a log that cannot identify ``names``: too short, or an axis or
    a motor they need without excitation (named, with what it cannot identify)."""
    least = max(MIN_DURATION, MIN_SEGMENTS * segment)
    if log.duration < least:
        raise ConfigError(f"{log.path}: {log.duration:.3g} s of samples is too short to identify "
                          f"anything: at least {least:g} s ({MIN_SEGMENTS} segments of "
                          f"{segment:g} s, and {MIN_DURATION:g} s) are needed")
    what = {"theta": ("the pitch axis", "spans", MIN_RANGE, "rad"),
            "psi": ("the yaw axis", "spans", MIN_RANGE, "rad"),
            "Vp": ("the front motor (Vp)", "varies by (std)", MIN_VOLTAGE_STD, "V"),
            "Vy": ("the rear motor (Vy)", "varies by (std)", MIN_VOLTAGE_STD, "V")}
    for signal, (label, verb, least_size, unit) in what.items():
        needing = [n for n in names if signal in FREE[n].needs]
        if not needing:
            continue
        values = log[signal]
        size = float(np.ptp(values)) if unit == "rad" else float(np.std(values))
        if size < least_size:
            raise ConfigError(f"{log.path}: no excitation on {label}: {signal} {verb} "
                              f"{size:.3g} {unit}, at least {least_size:g} {unit} is needed, so "
                              f"it cannot identify {', '.join(needing)} (leave them out of "
                              f"--params, or log a run that excites it: the "
                              f"identify_excitation scenario)")


def parse_names(text: str | None) -> tuple[str, ...]:
    """``--params`` (comma-separated names; None: :data:`DEFAULT_PARAMETERS`)."""
    if text is None:
        return DEFAULT_PARAMETERS
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in FREE]
    if unknown or not names:
        what = f"unknown {unknown[0]!r}" if unknown else "empty"
        raise ConfigError(f"--params {text!r}: {what}; the identification can fit "
                          f"{', '.join(FREE)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"--params {text!r}: a parameter named twice")
    return names


SINGULAR = 1e-9
"""Smallest eigenvalue of the parameters' normalised information matrix (their correlation
form, 1 on the diagonal) below which the log cannot tell them apart."""


def identify(log: Log, names: Sequence[str] = DEFAULT_PARAMETERS, segment: float = SEGMENT,
             sim_step: float = SIM_STEP, max_iterations: int = MAX_ITERATIONS) -> Fit:
    """Fit ``names`` to ``log`` (the module docstring says how).

    Raises
    ------
    ConfigError
        One line: a log too short or without excitation for ``names``
        (:func:`check_log`), or a parameter it cannot pin: without effect, a combination of
        the others, or a standard error above its typical size.
    """
    check_log(log, names, segment)
    values, start, evaluations = None, None, 0
    for seconds in stages(log.duration):
        part = log if seconds >= log.duration else head(log, seconds)
        problem = Problem(part, names, segment, sim_step, values)
        solution = solve(problem, max_iterations)
        values, start = problem.values(solution.x), start or problem.start
        evaluations += problem.evaluations
    errors, partners = _uncertainty(log, problem, solution)
    for name in problem.names:
        if errors[name] > FREE[name].typical:
            partner, r = partners[name]
            raise ConfigError(f"{log.path}: the log cannot pin {name}: its standard error "
                              f"{errors[name]:.3g} is larger than its typical size "
                              f"{FREE[name].typical:g} on an Aero 2 (most correlated with "
                              f"{partner}, {r:+.3f}); leave it out of --params")
    counts = solution.residual.reshape(-1, 2)
    notes = []
    if not solution.converged:
        notes.append(f"the fit {solution.message} before its tolerance: the values are where "
                     f"it was (raise --max-iterations)")
    return Fit(problem.names, values, errors, start, problem.parameters(values), partners,
               {"theta": float(np.sqrt(np.mean(counts[:, 0] ** 2))),
                "psi": float(np.sqrt(np.mean(counts[:, 1] ** 2)))},
               len(problem.starts), float(problem.t[1] - problem.t[0]), evaluations,
               solution.message, notes)


def _uncertainty(log: Log, problem: Problem, solution: Solution) -> tuple[dict[str, float],
                                                                 dict[str, tuple[str, float]]]:
    """Each fitted parameter's standard error and its most correlated other parameter."""
    covariance = _covariance(log, problem, solution.jacobian, solution.residual)
    names = problem.names
    transform = np.diag(problem.scale)  # scaled coordinates -> values
    for i, name in enumerate(names):
        coulomb = problem.excess_of.get(name)
        if coulomb in names:  # Fs = Fc + its excess
            transform[i, names.index(coulomb)] = problem.scale[names.index(coulomb)]
    cov = transform @ covariance @ transform.T
    errors = np.sqrt(np.diag(cov))
    correlation = cov / np.outer(errors, errors)
    partners = {}
    for i, name in enumerate(names):
        others = [j for j in range(len(names)) if j != i]
        j = max(others, key=lambda k: abs(correlation[i, k])) if others else i
        partners[name] = (names[j], float(correlation[i, j]) if others else 0.0)
    return dict(zip(names, errors.tolist())), partners


STAGE = 20.0
"""s of the log a first stage fits before the whole of a longer log is fitted from there: a
fit from the start set over a long log can stall where the stick-slip events are many
(measured: 60 s of the excitation scenario stalled with the yaw's damping 18 % and its
stiction 29 % off, and went to within 1.3 % of the true values through 20 s first)."""


def stages(duration: float) -> list[float]:
    """The lengths of the log the stages fit, s: :data:`STAGE` first when the log is at
    least half as long again, then the whole log."""
    return [STAGE, duration] if duration > 1.5 * STAGE else [duration]


def head(log: Log, seconds: float) -> Log:
    """The first ``seconds`` of ``log``."""
    keep = log.t <= log.t[0] + seconds
    return Log(log.path, {k: v[keep] for k, v in log.columns.items()}, log.comments, log.metadata)


def _covariance(log: Log, problem: Problem, jacobian: np.ndarray,
                residual: np.ndarray) -> np.ndarray:
    """The covariance of the scaled parameters (the segments' rates profiled out): the
    white-noise estimate s^2 (J'J)^-1 with each variance raised to the estimate clustered by
    segment where that is larger (a sandwich that lets residuals be correlated within a
    segment: quantisation is, while an axis moves slowly or sticks); the correlations are
    the white-noise estimate's. Raises ConfigError
    for a parameter without effect or one that is a combination of the others."""
    ng = len(problem.names)
    information = jacobian.T @ jacobian
    a_gg, a_gn, a_nn = information[:ng, :ng], information[:ng, ng:], information[ng:, ng:]
    schur = a_gg - a_gn @ np.linalg.solve(a_nn, a_gn.T)
    size = np.sqrt(np.clip(np.diag(schur), 0.0, None))
    for i, name in enumerate(problem.names):
        if size[i] <= SINGULAR * max(size.max(), 1e-300):
            raise ConfigError(f"{log.path}: the log cannot pin {name}: it has no effect on the "
                              f"simulated angles over this log; leave it out of --params")
    eigenvalues, vectors = np.linalg.eigh(schur / np.outer(size, size))
    if eigenvalues[0] < SINGULAR:
        order = np.argsort(-np.abs(vectors[:, 0]))
        name, partner = problem.names[order[0]], problem.names[order[1]]
        raise ConfigError(f"{log.path}: the log cannot pin {name}: its effect on the angles is "
                          f"that of a combination of the others ({partner} most); leave it "
                          f"out of --params")
    inverse = np.linalg.inv(information)
    dof = max(1, len(residual) - jacobian.shape[1])
    white = inverse * float(residual @ residual) / dof
    rows = [2 * s for s in problem.starts] + [len(residual)]
    scores = np.array([jacobian[a:b].T @ residual[a:b] for a, b in zip(rows, rows[1:])])
    clusters = len(scores)
    clustered = inverse @ (scores.T @ scores) @ inverse * clusters / max(1, clusters - 1)
    globals_white, globals_clustered = white[:ng, :ng], clustered[:ng, :ng]
    scale = np.sqrt(np.maximum(np.diag(globals_white), np.diag(globals_clustered))
                    / np.diag(globals_white))
    return globals_white * np.outer(scale, scale)
