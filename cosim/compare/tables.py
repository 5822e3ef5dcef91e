"""The tables of ``python -m cosim compare``: per case and controller, every column's mean and
standard deviation over all runs of all its tunings, and the spread between the tunings'
means (what the tuner's optimiser seed adds to the noise seed's spread).

- ``compare.md``: ``mean ± std [± s]``, s the sample standard deviation of the tunings'
  means (no bracket for one tuning);
- ``compare.csv``: the same as columns ``<label> mean``, ``<label> std``, ``<label> tuning
  std``; ``compare_tunings.csv``: one row per tuning, its own mean and standard deviation;
- the terminal table: the means of :data:`BRIEF`, each with s as a percentage of the mean.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.studies.worker import RunOutcome

COLUMNS = (
    # (label, how to get it from a run's flat metrics)
    ("RMSE theta (rad)", lambda m: m["theta.rmse"]),
    ("RMSE psi (rad)", lambda m: m["psi.rmse"]),
    ("steady |e| theta (rad)", lambda m: m["theta.steady_state_band"]),
    ("steady |e| psi (rad)", lambda m: m["psi.steady_state_band"]),
    ("peak |V| (V)", lambda m: max(m["Vp.peak_abs"], m["Vy.peak_abs"])),
    ("effort (V^2 s)", lambda m: m["Vp.effort"] + m["Vy.effort"]),
    ("total variation (V)", lambda m: m["Vp.total_variation"] + m["Vy.total_variation"]),
    ("saturated fraction", lambda m: max(m["Vp.saturated_fraction"], m["Vy.saturated_fraction"])),
)
BRIEF = (("steady θ", "steady |e| theta (rad)"), ("steady ψ", "steady |e| psi (rad)"),
         ("RMSE θ", "RMSE theta (rad)"), ("RMSE ψ", "RMSE psi (rad)"))
"""The columns the terminal table shows (short label, column): mean and the tunings'
spread in % fit 100 columns; compare.md has every column with both spreads."""
LEGEND = ("Cells: mean ± standard deviation over all complete runs of all tunings (noise "
          "seeds x tunings); [± s]: the sample standard deviation of the tunings' means, "
          "the spread the tuner's optimiser seed adds. runs: complete/total.")


@dataclass(frozen=True)
class Cell:
    """One column of one row: over all runs, and between the tunings' means (nan: n/a)."""

    mean: float
    std: float
    tuning_std: float


@dataclass(frozen=True)
class Row:
    """One case and controller: its tunings' labels, run counts and cells by column label."""

    scenario: str
    controller: str
    tunings: tuple[str, ...]
    runs: int
    failed: int
    cells: dict[str, Cell]
    per_tuning: dict[str, dict[str, tuple[float, float]]]
    """tuning label -> column label -> (mean, std) over that tuning's runs."""


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1; 0 for one value); nan for none or for a
    non-finite value among them."""
    if not len(values) or not np.all(np.isfinite(values)):
        return math.nan, math.nan
    return float(values.mean()), float(values.std(ddof=1)) if len(values) > 1 else 0.0


def summarize(scenario: str, controller: str,
              by_tuning: dict[str, list[RunOutcome]]) -> Row:
    """The row of ``controller`` on ``scenario`` from each tuning's outcomes; a column with
    a non-finite value in any complete run is n/a."""
    cells, per_tuning = {}, {label: {} for label in by_tuning}
    everything = [o for outcomes in by_tuning.values() for o in outcomes]
    complete = [o for o in everything if o.status == "complete"]
    for label, get in COLUMNS:
        mean, std = _mean_std(np.array([get(o.metrics) for o in complete]))
        for tuning, outcomes in by_tuning.items():
            per_tuning[tuning][label] = _mean_std(np.array(
                [get(o.metrics) for o in outcomes if o.status == "complete"]))
        means = np.array([per_tuning[t][label][0] for t in by_tuning])
        cells[label] = Cell(mean, std, _mean_std(means)[1] if math.isfinite(mean) else math.nan)
    return Row(scenario, controller, tuple(by_tuning), len(everything),
               len(everything) - len(complete), cells, per_tuning)


def _runs(row: Row) -> str:
    return f"{row.runs - row.failed}/{row.runs}"


def _cell(cell: Cell, tunings: int) -> str:
    if not math.isfinite(cell.mean):
        return "n/a"
    text = f"{cell.mean:.3g} ± {cell.std:.2g}"
    return text + (f" [± {cell.tuning_std:.2g}]" if tunings > 1 else "")


def format_table(rows: list[Row]) -> str:
    """A Markdown table: mean ± std over all runs [± std of the tunings' means]."""
    header = ["scenario", "controller", "tunings", "runs", *(label for label, _ in COLUMNS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [row.scenario, row.controller, ", ".join(row.tunings), _runs(row),
                 *(_cell(row.cells[label], len(row.tunings)) for label, _ in COLUMNS)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + ["", LEGEND])


def format_brief(rows: list[Row]) -> str:
    """A plain-text table of the means of :data:`BRIEF`, each with the tunings' spread as a
    percentage of the mean, for the terminal."""
    header = ["case", "controller", "runs", *(label for label, _ in BRIEF)]
    lines = [header]
    for row in rows:
        lines.append([row.scenario, row.controller, _runs(row),
                      *(_brief(row.cells[column], len(row.tunings)) for _, column in BRIEF)])
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip()
                     for line in lines)


def _brief(cell: Cell, tunings: int) -> str:
    if not math.isfinite(cell.mean):
        return "n/a"
    if tunings < 2 or not cell.mean:
        return f"{cell.mean:.3g}"
    return f"{cell.mean:.3g} ±{100 * cell.tuning_std / abs(cell.mean):.0f}%"


def write_tables(rows: list[Row], out: Path) -> None:
    """compare.csv (one row per case and controller), compare_tunings.csv (one row per
    tuning) and compare.md."""
    with (out / "compare.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scenario", "controller", "tunings", "runs", "failed",
                         *(f"{label} {stat}" for label, _ in COLUMNS
                           for stat in ("mean", "std", "tuning std"))])
        for row in rows:
            writer.writerow([row.scenario, row.controller, " ".join(row.tunings), row.runs,
                             row.failed, *(repr(v) for label, _ in COLUMNS for v in (
                                 row.cells[label].mean, row.cells[label].std,
                                 row.cells[label].tuning_std))])
    with (out / "compare_tunings.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scenario", "controller", "tuning",
                         *(f"{label} {stat}" for label, _ in COLUMNS for stat in ("mean", "std"))])
        for row in rows:
            for tuning, cells in row.per_tuning.items():
                writer.writerow([row.scenario, row.controller, tuning,
                                 *(repr(v) for label, _ in COLUMNS for v in cells[label])])
    (out / "compare.md").write_text(format_table(rows) + "\n", encoding="utf-8")
