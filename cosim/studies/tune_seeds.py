"""Tuning repeated over several optimiser seeds (``python -m cosim tune FILE --optimizer-seeds
N``): differential evolution is stochastic, so one run's best gains say little about how
well the objective pins them down. Each seed runs the whole budget into ``seed_<k>/``; the
spread of the best objective and of each gain over the seeds goes to ``seeds.md`` and
``seeds.json``, and the best of all to ``best_gains.toml`` beside them (that seed's file
with a first line saying so).

The evaluation scenario's noise seeds are not the tuning ones: the shipped tune files tune
on ``realistic`` (noise seed 101), and ``compare`` evaluates on seeds 1..N.
"""
from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import replace
from pathlib import Path
from typing import Any

from .results import check_table_free
from .tune import TuneSpec, tune


def tune_over_seeds(spec: TuneSpec, out_dir: Path, args: argparse.Namespace, count: int) -> int:
    """Tune with optimiser seeds ``spec.seed`` .. ``spec.seed + count - 1``; the exit status
    (the first non-zero one stops the series: what finished is on disk)."""
    seeds = range(spec.seed, spec.seed + count)
    for seed in seeds:  # every seed's folder free before the first one runs
        check_table_free(out_dir / f"seed_{seed}" / "history.csv", resume=False, resumable=False)
    results = []
    for seed in seeds:
        print(f"{spec.name}: optimiser seed {seed} ({seed - spec.seed + 1} of {count})")
        folder = out_dir / f"seed_{seed}"
        status = tune(replace(spec, seed=seed), folder, args)
        summary = folder / "tune.json"
        if summary.is_file():
            results.append((seed, json.loads(summary.read_text(encoding="utf-8"))))
        if status:
            break
    if results:
        report = spread(results)
        (out_dir / "seeds.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        text = format_spread(spec.name, report)
        (out_dir / "seeds.md").write_text(text + "\n", encoding="utf-8")
        tried = [row["seed"] for row in report["seeds"]]
        best = (out_dir / f"seed_{report['best_seed']}" / "best_gains.toml").read_text(encoding="utf-8")
        (out_dir / "best_gains.toml").write_text(
            f"# The best of optimiser seeds {', '.join(map(str, tried))} (seeds.md): seed "
            f"{report['best_seed']}'s seed_{report['best_seed']}/best_gains.toml.\n" + best,
            encoding="utf-8")
        print(text)
        print(f"gains file (best over the seeds): {out_dir / 'best_gains.toml'}")
    return status


def spread(results: list[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
    """Per seed the best objective and gains; over the seeds each one's min, max, mean and
    sample standard deviation (0 for one seed), and the seed whose objective is lowest."""
    def stats(values: list[float]) -> dict[str, float]:
        return {"min": min(values), "max": max(values), "mean": statistics.fmean(values),
                "std": statistics.stdev(values) if len(values) > 1 else 0.0}

    names = list(results[0][1]["best"])
    objectives = [r["best_objective"] for _, r in results]
    return {
        "seeds": [{"seed": seed, "objective": r["best_objective"], "start_objective":
                   r["start_objective"], "evaluations": r["evaluations"], "best": r["best"]}
                  for seed, r in results],
        "objective": stats(objectives),
        "gains": {name: stats([r["best"][name] for _, r in results]) for name in names},
        "best_seed": results[min(range(len(results)), key=objectives.__getitem__)][0],
    }


def format_spread(name: str, report: dict[str, Any]) -> str:
    """A Markdown table: one row per seed, then the spread of each column."""
    names = list(report["gains"])
    header = ["seed", "objective", *(n.split(".", 1)[1] for n in names)]
    lines = [f"{name}: best of each optimiser seed", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in report["seeds"]:
        lines.append("| " + " | ".join([str(row["seed"]), f"{row['objective']:.5g}",
                                        *(f"{row['best'][n]:.4g}" for n in names)]) + " |")
    columns = [report["objective"], *(report["gains"][n] for n in names)]
    for stat in ("mean", "std", "min", "max"):
        lines.append("| " + " | ".join([stat, *(f"{c[stat]:.4g}" for c in columns)]) + " |")
    objective = report["objective"]
    relative = objective["std"] / objective["mean"] if objective["mean"] else float("nan")
    lines += ["", f"The best objective varies by {relative:.1%} (std / mean) over "
                  f"{len(report['seeds'])} seeds; seed {report['best_seed']} is best."]
    return "\n".join(lines)
