"""``python -m cosim tune FILE``: gains that minimise a stated objective, found by scipy's
differential evolution whose populations run through the study engine in parallel.

Objective of one run (all terms from the ``python -m cosim`` metrics, on the true angles)::

    J = w_iae (IAE_theta + IAE_psi) + w_steady (steady_theta + steady_psi)
        + w_effort (effort_Vp + effort_Vy) + w_tv (TV_Vp + TV_Vy)
        [+ saturation_penalty (1 + sat_Vp + sat_Vy) if |V| reached V_max]

``steady`` is the metric ``steady_state_band``: max |e| of the true angle from the
scenario's ``metrics.steady_state_from`` to the end (rad), the figure the paper's bounds and
``compare`` judge; IAE (rad s) is dominated by the start and the tracking lag, so without
this term the tuner never sees the steady error it is compared on. The tune file's
``[objective]`` keys are ``iae`` (per rad s), ``steady`` (per rad), ``effort`` (per V^2 s),
``total_variation`` (per V) and ``saturation_penalty``; a ``steady`` weight needs a steady
window inside the run (``duration`` past ``steady_state_from``), which is checked when the
file is read.

|V| <= V_max is the constraint: the controller FMU limits its output, so a run that reached
the limit (saturated fraction > 0) is penalised rather than rejected; a failed run scores
:data:`FAILED_OBJECTIVE`. The best gains are written as a gains file that ``python -m cosim
run --gains FILE`` takes; every evaluation goes to ``history.csv`` as it finishes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.exceptions import ConfigError, StudyInterrupted
from cosim.tomlfile import Fields, read_toml, shown

from .engine import Engine, make_engine
from .file import MAX_RUNS, STUDY_DIR, resolve_study_path, scenario_field
from .results import ResultsTable
from .study import Prepared, RunBar, execute, prepare
from .worker import RunOutcome

FAILED_OBJECTIVE = 1e12


@dataclass(frozen=True)
class Objective:
    """Weights of the objective (see the module docstring)."""

    iae: float = 1.0
    """per rad s of IAE (theta + psi)"""
    steady: float = 0.0
    """per rad of steady-state error (theta + psi), max |e| from ``steady_state_from``"""
    effort: float = 0.0
    """per V^2 s of effort (Vp + Vy)"""
    total_variation: float = 0.0
    """per V of total variation (Vp + Vy)"""
    saturation_penalty: float = 1000.0

    WEIGHTS = ("iae", "steady", "effort", "total_variation", "saturation_penalty")
    """The ``[objective]`` keys of a tune file, as the fields are named."""

    def __call__(self, outcome: RunOutcome) -> float:
        if outcome.status != "complete":
            return FAILED_OBJECTIVE
        m = outcome.metrics
        value = (self.iae * (m["theta.iae"] + m["psi.iae"])
                 + self.effort * (m["Vp.effort"] + m["Vy.effort"])
                 + self.total_variation * (m["Vp.total_variation"] + m["Vy.total_variation"]))
        if self.steady:  # only then: an empty window's nan must not fail a run that ignores it
            value += self.steady * (m["theta.steady_state_band"] + m["psi.steady_state_band"])
        saturated = m["Vp.saturated_fraction"] + m["Vy.saturated_fraction"]
        if saturated > 0:
            value += self.saturation_penalty * (1.0 + saturated)
        return value if math.isfinite(value) else FAILED_OBJECTIVE

    def describe(self) -> str:
        """The objective as a formula of its weights, for the files a tuning writes."""
        terms = [f"{getattr(self, name):g} {label}" for name, label in (
            ("iae", "IAE"), ("steady", "steady"), ("effort", "effort"),
            ("total_variation", "TV")) if getattr(self, name)]
        return (f"J = {' + '.join(terms) or '0'} "
                f"(+ {self.saturation_penalty:g} (1 + sat) if saturated)")


@dataclass(frozen=True)
class TuneSpec:
    """A parsed tune file."""

    name: str
    scenario: object
    bounds: dict[str, tuple[float, float]]
    objective: Objective
    maxiter: int
    population: int
    seed: int
    source: Path
    controller: str | None = None


def load_tune(path: Path | str) -> TuneSpec:
    """Read a tune file strictly (see ``cosim/studies/tune_ipbsmc.toml``)."""
    path = resolve_study_path(path, "tune")
    f = Fields(read_toml(path), path)
    scenario = scenario_field(f, path)
    controller = f.get("controller", str, None)
    params = f.table("parameters", required=True)
    bounds = {}
    for key in params.data:
        sub = params.table(key)
        low, high = sub.get("low", float), sub.get("high", float)
        sub.done()
        if not (math.isfinite(low) and math.isfinite(high) and high > low):
            raise ConfigError(f"{path}: field 'parameters.{key}': need finite low < high, "
                              f"got {low}, {high}")
        bounds[key] = (low, high)
    params.done()
    if not bounds:
        raise ConfigError(f"{path}: field 'parameters' is empty: nothing to tune")
    o = f.table("objective")
    objective = Objective(**{name: o.get(name, float, getattr(Objective, name))
                             for name in Objective.WEIGHTS})
    o.done()
    for name in Objective.WEIGHTS:
        if not 0 <= getattr(objective, name) < math.inf:  # inf was taken: every J inf or nan
            raise ConfigError(f"{path}: field 'objective.{name}' must be >= 0 and finite")
    window = scenario.metrics.steady_state_from
    if objective.steady and not window < scenario.duration:
        raise ConfigError(f"{path}: field 'objective.steady': the steady window is empty (the "
                          f"scenario's metrics.steady_state_from {window:g} s, duration "
                          f"{scenario.duration:g} s): set 'duration' past it")
    opt = f.table("optimizer")
    maxiter, population = opt.get("maxiter", int, 10), opt.get("population", int, 24)
    seed = opt.seed("seed", 1)
    opt.done()
    if maxiter < 1:
        raise ConfigError(f"{path}: field 'optimizer.maxiter' must be >= 1, got {maxiter}")
    if population < 5:
        raise ConfigError(f"{path}: field 'optimizer.population' must be >= 5, got {population}")
    if (maxiter + 1) * population > MAX_RUNS:  # 10**8 reached 4.9 GB before a MemoryError
        raise ConfigError(f"{path}: fields 'optimizer.maxiter' and 'optimizer.population' plan "
                          f"(maxiter + 1) x population = {shown((maxiter + 1) * population)} "
                          f"runs, more than the {MAX_RUNS:,} a study may have")
    spec = TuneSpec(f.name("name", path.stem), scenario, bounds, objective, maxiter,
                    population, seed, path, controller)
    f.done()
    return spec


class Evaluator:
    """Scores parameter vectors through the engine; records every evaluation."""

    def __init__(self, spec: TuneSpec, prepared: Prepared, engine: Engine,
                 table: ResultsTable, bar: RunBar) -> None:
        self.spec, self.prepared, self.engine, self.table = spec, prepared, engine, table
        self.names = list(spec.bounds)
        self.bar = bar
        self.generation = 0
        self.scores: list[float] = []
        self.best: tuple[float, dict[str, float]] = (math.inf, {})

    def evaluate(self, vectors: list[np.ndarray]) -> list[float]:
        first = len(self.scores)
        tasks = [self.prepared.task(first + i, dict(zip(self.names, map(float, x))))
                 for i, x in enumerate(vectors)]
        generation = self.generation
        self.generation += 1
        outcomes = {o.run_id: o for o in execute(
            self.engine, tasks, self.table, self.spec.name, len(tasks), bar=self.bar,
            extra_of=lambda o: {"objective": self.spec.objective(o), "generation": generation})}
        scores = [self.spec.objective(outcomes[t.run_id]) for t in tasks]
        for task, score in zip(tasks, scores):
            self.scores.append(score)
            if score < self.best[0]:
                self.best = (score, task.values)
        return scores

    def map(self, _func, population) -> list[float]:
        """scipy's ``workers`` map: the whole population in parallel (``_func`` is scipy's
        wrapper of the same objective, evaluated here through the engine instead)."""
        return self.evaluate(list(population))


def initial_population(bounds: list[tuple[float, float]], population: int,
                       seed: int) -> np.ndarray:
    """A Latin hypercube of ``population`` points in the ``bounds`` (low, high) of each
    parameter, seeded (scipy puts the start point in place of the first): the budget,
    (maxiter + 1) x population evaluations, does not depend on how many parameters are
    tuned, so controllers with more or fewer gains get the same number of runs."""
    from scipy.stats import qmc

    low, high = np.array(bounds, dtype=float).T
    sample = qmc.LatinHypercube(d=len(bounds), seed=seed).random(population)
    return qmc.scale(sample, low, high)


def write_gains(path: Path, spec: TuneSpec, prepared: Prepared, values: dict[str, float],
                score: float, start_score: float, command: str, evaluations: int) -> None:
    """A gains file for ``python -m cosim run --gains``; its header says how it was found
    (``command``, the optimiser seed, the scenario, the objective)."""
    tables: dict[str, dict[str, float]] = {"controller": {}, "plant": {}}
    for name, value in values.items():
        target = prepared.targets[name]
        tables[target.role][target.variable] = value
    scenario = spec.scenario
    lines = [f"# Tuned by '{command}', optimiser seed {spec.seed}, on scenario {scenario.name!r}",
             f"# ({scenario.duration:g} s, steady window from {scenario.metrics.steady_state_from:g} s), "
             f"{evaluations} evaluations: objective {score:.6g}, start {start_score:.6g},",
             f"# {spec.objective.describe()}.",
             "# Use: python -m cosim run --scenario NAME --gains THIS_FILE"]
    for table, entries in tables.items():
        if entries:
            lines.append(f"\n[{table}]")
            lines += [f"{k} = {v!r}" for k, v in entries.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def tune(spec: TuneSpec, out_dir: Path, args: argparse.Namespace) -> int:
    """Run the optimisation; write history.csv, best_gains.toml, tune.json, convergence.png."""
    from scipy.optimize import differential_evolution

    prepared = prepare(spec.scenario, list(spec.bounds), (), spec.source, args.system,
                       args.fmu_dir, controller=spec.controller)
    for name, t in prepared.targets.items():
        if t.role == "disturbance" or t.type != "Real":
            raise ConfigError(f"{spec.source}: parameter {name!r}: only Real FMU parameters can be tuned")
    start = np.array([min(max(prepared.nominal[n], lo), hi) for n, (lo, hi) in spec.bounds.items()])
    out_dir.mkdir(parents=True, exist_ok=True)
    table = ResultsTable(out_dir / "history.csv", list(spec.bounds), resume=False,
                         extra=("objective", "generation"), resumable=False)
    bar = RunBar(spec.name, (spec.maxiter + 1) * spec.population, enabled=not args.no_progress)
    status = 0
    try:
        with make_engine(prepared.payload, args.workers, args.dask) as engine:
            evaluator = Evaluator(spec, prepared, engine, table, bar)
            try:
                # scipy puts x0 first in the initial population: evaluation 0 is the start.
                bounds = list(spec.bounds.values())
                result = differential_evolution(
                    lambda x: math.nan, bounds, x0=start, seed=spec.seed, maxiter=spec.maxiter,
                    init=initial_population(bounds, spec.population, spec.seed), polish=False,
                    updating="deferred", workers=evaluator.map, tol=0.0)  # the whole budget
                message = str(result.message)
            except (StudyInterrupted, KeyboardInterrupt) as exc:
                message = f"stopped early: {exc or 'interrupted'}"
                print(f"error: {message}; the evaluations so far are in {table.path}", file=sys.stderr)
                status = 1
    finally:
        bar.close()
        table.close()
    if not evaluator.scores:
        return status
    start_score = evaluator.scores[0]
    best_score, best = evaluator.best
    if best_score >= FAILED_OBJECTIVE:  # no gains to give: every run failed
        print(f"error: {spec.source}: every one of the {len(evaluator.scores)} evaluations "
              f"failed (their errors are in {table.path}): no gains file written; narrow the "
              f"[parameters] bounds to gains the controller accepts", file=sys.stderr)
        return 1
    shipped = spec.source.parent.resolve() == STUDY_DIR.resolve()
    command = f"python -m cosim tune {spec.source.stem if shipped else spec.source}"
    if args.optimizer_seeds > 1:
        command += f" --optimizer-seeds {args.optimizer_seeds}"
    write_gains(out_dir / "best_gains.toml", spec, prepared, best, best_score, start_score,
                command, len(evaluator.scores))
    (out_dir / "tune.json").write_text(json.dumps(
        {"tune": str(spec.source), "evaluations": len(evaluator.scores), "start": dict(zip(spec.bounds, start.tolist())),
         "start_objective": start_score, "best": best, "best_objective": best_score,
         "optimizer": "scipy.optimize.differential_evolution", "message": message}, indent=2) + "\n",
        encoding="utf-8")
    if not args.no_plots:
        from .plots import plot_convergence
        plot_convergence(np.array(evaluator.scores), out_dir, f"{spec.name}: objective")
    print(f"best objective {best_score:.6g} (start {start_score:.6g}) after "
          f"{len(evaluator.scores)} evaluations: " + ", ".join(f"{k} = {v:.6g}" for k, v in best.items()))
    print(f"gains file: {out_dir / 'best_gains.toml'}")
    return status


