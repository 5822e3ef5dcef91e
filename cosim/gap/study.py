"""``python -m cosim gap``: how much of the paper's hardware figures the plant's
non-idealities explain.

Order of work: the terms file and the paper's figures are read and checked; both cases are
prepared (names against the FMUs, the noise calibrated once on the twin); then, through one
engine, the twin, each term alone at both ends of its range, all terms together at the end
nearer the paper, the optimiser's populations (from that combination), and the closest
combination at every encoder phase; each run appended to ``runs.csv`` as it finishes (``--resume`` takes what is there).
Run ids are the plan's order, blocks of a fixed size, so the same file and options give the
same ids.
"""
from __future__ import annotations

import argparse
import sys

from cosim.exceptions import StudyInterrupted
from cosim.studies.engine import make_engine
from cosim.studies.study import RunBar

from .figures import contributions, resolution
from .paper import CASES, Target, distance, load_targets
from .plan import Config, GapPlan
from .report import write_report
from .run import GapRuns
from .result import GapResult, Row
from .search import search
from .terms import TERMS_FILE, GapSpec, load_terms



class Blocks:
    """Run ids in blocks of fixed sizes, in the plan's order."""

    def __init__(self) -> None:
        self.next = 0

    def take(self, size: int) -> int:
        first, self.next = self.next, self.next + size
        return first


def run_gap(args: argparse.Namespace) -> int:
    """Run (or resume) the gap study into ``args.out``; the exit status."""
    spec = load_terms(args.terms or TERMS_FILE)
    targets = load_targets()
    plan = GapPlan(spec, targets, args.system, args.fmu_dir)
    floors = {case: resolution((int(plan.twin[case]["counts_pitch"]),
                                int(plan.twin[case]["counts_yaw"])), p.scenario.step,
                               p.scenario.steps) for case, p in plan.cases.items()}
    runs = GapRuns(plan, args.out, args.resume)
    budget = _planned_runs(spec, plan)
    print(f"gap: {len(spec.terms)} terms, {budget} runs, {len(runs.table.rows)} already done "
          f"-> {args.out}")
    bar = RunBar("gap", budget, len(runs.table.rows), not args.no_progress)
    try:
        with make_engine(plan.payload, args.workers, args.dask) as engine:
            runs.use(engine, bar)
            result = _study(spec, targets, plan, floors, runs)
    except StudyInterrupted as exc:
        return _interrupted(str(exc), runs, budget, 1)
    except KeyboardInterrupt:
        return _interrupted("interrupted", runs, budget, 130)
    finally:
        bar.close()
        runs.close()
    result.runs = len(runs.table.rows)
    write_report(result, args.out)
    return 0


def _planned_runs(spec: GapSpec, plan: GapPlan) -> int:
    fixed = plan.runs_per_config(spec.phases) * (1 + 2 * len(spec.terms) + 1 + 1)
    return fixed + plan.runs_per_config(1) * (spec.maxiter + 1) * spec.population


def _study(spec: GapSpec, targets: tuple[Target, ...], plan: GapPlan,
           floors: dict[str, dict[str, float]], runs: GapRuns) -> GapResult:
    blocks = Blocks()

    def rows(configs: list[tuple[Config, str]], twin: Row | None) -> list[Row]:
        firsts = [(c, blocks.take(plan.runs_per_config(c.phases))) for c, _ in configs]
        out = []
        for (config, kind), figures in zip(configs, runs.figures(firsts)):
            row = Row(config.label, kind, config.point, figures,
                      distance(targets, {c: figures[c].mean for c in CASES}, floors))
            if twin is not None:
                row.changes = {c: contributions(figures[c], twin.figures[c], floors[c])
                               for c in CASES}
            out.append(row)
        return out

    twin = rows([(Config("twin", {}, spec.phases), "twin")], None)[0]
    screened = rows([(Config(f"{t.name} {t.describe(x)}", {t.name: x}, spec.phases), "term")
                     for t in spec.terms for x in (t.low, t.high)], twin)
    ends = {t.name: {"low": screened[2 * i], "high": screened[2 * i + 1]}
            for i, t in enumerate(spec.terms)}
    nearer = {name: "low" if e["low"].distance < e["high"].distance else "high"
              for name, e in ends.items()}
    point = {t.name: t.low if nearer[t.name] == "low" else t.high for t in spec.terms}
    all_at_ends = rows([(Config("all at their nearer ends", point, spec.phases), "all")],
                       twin)[0]

    # The optimiser varies the terms that change a figure the distance weighs, at either end.
    weighted = [t for t in targets if t.weight > 0]
    searched = tuple(t for t in spec.terms if any(
        ends[t.name][end].changes[w.case][w.figure] is not None
        for end in ("low", "high") for w in weighted))
    per_point = plan.runs_per_config(1)
    first = blocks.take((spec.maxiter + 1) * spec.population * per_point)
    evaluated = 0

    def evaluate(points: list[dict[str, float]]) -> list[float]:
        nonlocal evaluated
        configs = [(Config(f"search {evaluated + i}", p, 1), first + (evaluated + i) * per_point)
                   for i, p in enumerate(points)]
        evaluated += len(points)
        return [distance(targets, {c: f[c].mean for c in CASES}, floors)
                for f in runs.figures(configs)]

    found = None
    if searched:  # from every term at its nearer end: the search starts where that got to
        found = search(searched, point, evaluate, spec.population, spec.maxiter, spec.seed)
    best = found.best[0] if found else {}
    closest = rows([(Config("closest (optimiser)", best, spec.phases), "closest")], twin)[0]
    return GapResult(spec, targets, plan, floors, twin, ends, nearer, all_at_ends, searched,
                     found, closest)


def _interrupted(reason: str, runs: GapRuns, total: int, status: int) -> int:
    print(f"error: {reason}; {len(runs.table.rows)} of {total} runs are in {runs.table.path}: "
          f"run again with --resume for the rest", file=sys.stderr)
    return status
