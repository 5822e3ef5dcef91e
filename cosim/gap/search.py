"""The closest combination: scipy's differential evolution over the terms that change a
figure the distance weighs, within their ranges, each population evaluated at once (so its
runs go through the engine in parallel), from a given start as the first point (the gap
study's: every term at the end of its range nearer the paper).

The search is deterministic: the same seed and the same distances propose the same points,
which is what lets ``--resume`` take the evaluations already in ``runs.csv``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from cosim.studies.tune import initial_population

from .terms import Term

Evaluate = Callable[[list[dict[str, float]]], list[float]]
"""Points (term name -> value) to their distances, all at once."""


@dataclass
class Search:
    """Every evaluation of a search: its point, its distance and its generation."""

    terms: tuple[Term, ...]
    points: list[dict[str, float]] = field(default_factory=list)
    distances: list[float] = field(default_factory=list)
    generations: list[int] = field(default_factory=list)
    message: str = ""

    @property
    def best(self) -> tuple[dict[str, float], float]:
        """The closest point found and its distance (the first of equals)."""
        i = int(np.argmin(self.distances))
        return self.points[i], self.distances[i]

    def best_by_generation(self) -> list[float]:
        """The least distance found by the end of each generation."""
        out, best = [], math.inf
        for g in range(max(self.generations, default=-1) + 1):
            best = min([best] + [d for d, k in zip(self.distances, self.generations) if k == g])
            out.append(best)
        return out


def search(terms: tuple[Term, ...], start: dict[str, float], evaluate: Evaluate,
           population: int, maxiter: int, seed: int) -> Search:
    """Differential evolution over ``terms`` in [low, high] from ``start`` (clipped into the
    box): (maxiter + 1) x population evaluations (no early stop, no polishing)."""
    from scipy.optimize import differential_evolution

    record = Search(terms)
    bounds = [(t.low, t.high) for t in terms]
    x0 = np.array([min(max(start[t.name], t.low), t.high) for t in terms])

    def batch(_func, population_vectors) -> list[float]:
        points = [{t.name: float(x) for t, x in zip(terms, vector)} for vector in population_vectors]
        distances = evaluate(points)
        generation = max(record.generations, default=-1) + 1
        record.points += points
        record.distances += [float(d) for d in distances]
        record.generations += [generation] * len(points)
        # a failed run (inf) is far but finite to scipy: inf energies make its spread nan
        return [d if math.isfinite(d) else 1e12 for d in distances]

    result = differential_evolution(
        lambda x: math.nan, bounds, x0=x0, seed=seed, maxiter=maxiter,
        init=initial_population(bounds, population, seed), polish=False, updating="deferred",
        workers=batch, tol=0.0, atol=0.0)
    record.message = str(result.message)
    return record
