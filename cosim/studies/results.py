"""The study table: one row per run, appended (and flushed to disk) as each run finishes,
so an interrupted study loses nothing finished; ``--resume`` reads it back and runs only
the missing ids. Plus the summary: percentiles of every metric over the complete runs.

Columns: ``run_id, status, error, wall_time_s, <parameters...>, <metrics...>``.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from cosim.exceptions import ConfigError
from cosim.report.metrics import METRIC_NAMES

from .worker import RunOutcome

FIXED_COLUMNS = ("run_id", "status", "error", "wall_time_s")
PERCENTILES = (5, 25, 50, 75, 95)


def columns_of(parameter_names: list[str], extra: tuple[str, ...] = ()) -> list[str]:
    """The table's header (``extra``: columns of the caller's own, e.g. the objective)."""
    return [*FIXED_COLUMNS, *parameter_names, *extra, *METRIC_NAMES]


def _number(text: str) -> float:
    if text == "":
        return math.nan
    if text in ("True", "False"):
        return float(text == "True")
    return float(text)


def row_metrics(row: dict[str, str]) -> dict[str, float]:
    """The flat metrics of a row of a table read back (NaN where a cell is empty)."""
    return {name: _number(row.get(name, "")) for name in METRIC_NAMES}


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def check_table_free(path: Path, resume: bool, resumable: bool = True) -> None:
    """A table already at ``path`` is a :class:`ConfigError` unless the study resumes it."""
    if not resume and path.exists() and path.stat().st_size > 0:
        raise ConfigError(f"{path}: a table is already there: use another --out"
                          + (" or --resume to complete it" if resumable else ""))


def check_same_plan(plan_path: Path, fingerprint: str, resume: bool, other: str) -> None:
    """Resuming into a folder whose plan file (``{"fingerprint": ...}``) records another
    plan is a :class:`ConfigError`: ``other`` says what the runs on disk were planned with."""
    if resume and plan_path.is_file():
        earlier = json.loads(plan_path.read_text(encoding="utf-8")).get("fingerprint")
        if earlier != fingerprint:
            raise ConfigError(f"{plan_path}: {other}: use another --out")


class ResultsTable:
    """``runs.csv`` of a study, opened for appending.

    ``keep_rows`` False keeps only the ids of the rows it appends, not their cells: a study
    of tens of thousands of runs would otherwise hold every row it wrote (about 9 KB each,
    benchmarks/study_memory.py) in the main process until it ends.
    """

    def __init__(self, path: Path, parameter_names: list[str], resume: bool,
                 extra: tuple[str, ...] = (), resumable: bool = True,
                 keep_rows: bool = True) -> None:
        self.path = path
        self.keep_rows = keep_rows
        self.columns = columns_of(parameter_names, extra)
        self.extra = extra
        self.parameter_names = parameter_names
        self.rows: dict[int, dict[str, str]] = {}
        if path.exists() and resume:
            _cut_partial_line(path)
            self.rows = self._read()
        else:
            check_table_free(path, resume, resumable)
        self._ids = set(self.rows)
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists() or path.stat().st_size == 0
        self.handle = path.open("a", newline="", encoding="utf-8")
        self.writer = csv.writer(self.handle)
        if new:
            self.writer.writerow(self.columns)
            self._flush()

    def _read(self) -> dict[int, dict[str, str]]:
        with self.path.open(newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header != self.columns:
                raise ConfigError(f"{self.path}: written by another study (its columns differ); "
                                  f"use another --out, or delete it")
            rows = {}
            for line in reader:
                if len(line) != len(header):
                    continue  # a row cut short by a crash: that run is simply missing
                row = dict(zip(header, line))
                rows[int(row["run_id"])] = row
        return rows

    def check_planned(self, planned: dict[int, dict[str, Any]]) -> None:
        """Every row on disk must be the run the study plans under that id."""
        for run_id, row in self.rows.items():
            values = planned.get(run_id)
            if values is None or any(not math.isclose(_number(row[n]), float(values[n]),
                                                      rel_tol=1e-12, abs_tol=0.0)
                                     for n in self.parameter_names):
                raise ConfigError(f"{self.path}: run {run_id} on disk has other parameter values "
                                  f"than the study file plans: the file changed; use another --out")

    def done_ids(self) -> set[int]:
        """Runs already in the table."""
        return set(self._ids)

    def add(self, outcome: RunOutcome, extra: dict[str, Any] | None = None) -> None:
        """Append one run (and the values of the ``extra`` columns) and push it to disk."""
        extra = extra or {}
        row = {"run_id": outcome.run_id, "status": outcome.status,
               "error": outcome.error.replace("\n", " "), "wall_time_s": outcome.wall_time,
               **{n: outcome.values[n] for n in self.parameter_names},
               **{n: extra.get(n, math.nan) for n in self.extra},
               **{n: outcome.metrics.get(n, math.nan) for n in METRIC_NAMES}}
        self.writer.writerow([_cell(row[c]) for c in self.columns])
        self._ids.add(outcome.run_id)
        if self.keep_rows:
            self.rows[outcome.run_id] = {c: _cell(row[c]) for c in self.columns}
        self._flush()

    def _flush(self) -> None:
        self.handle.flush()
        os.fsync(self.handle.fileno())  # a crashed machine keeps what was written

    def close(self) -> None:
        self.handle.close()


def _cut_partial_line(path: Path) -> None:
    """Drop a last row that a crash cut short (no newline): that run is simply missing, and
    the next row must not be appended to it."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with path.open("r+b") as handle:
            handle.truncate(end)


def read_table(path: Path) -> dict[str, np.ndarray | list[str]]:
    """A study table as columns: numbers as float arrays, ``status``/``error`` as lists,
    sorted by run id (one row per id, the last written; rows cut short are skipped)."""
    with Path(path).open(newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        header = next(reader, [])
        by_id = {}
        for line in reader:
            if len(line) == len(header):
                try:
                    by_id[int(line[0])] = dict(zip(header, line))
                except ValueError:
                    continue
    rows = [by_id[k] for k in sorted(by_id)]
    out: dict[str, Any] = {}
    for name in rows[0].keys() if rows else []:
        values = [r[name] for r in rows]
        if name in ("status", "error"):
            out[name] = values
        else:
            out[name] = np.array([_number(v) for v in values])
    return out


def summarize_table(path: Path) -> dict[str, Any]:
    """Counts and, per metric over the complete runs, mean, std, min, percentiles, max."""
    table = read_table(path)
    status = table.get("status", [])
    complete = np.array([s == "complete" for s in status], dtype=bool)
    summary: dict[str, Any] = {"runs": len(status), "complete": int(complete.sum()),
                               "failed": int((~complete).sum()), "metrics": {}}
    for name in METRIC_NAMES:
        values = np.asarray(table[name])[complete] if len(status) else np.zeros(0)
        values = values[np.isfinite(values)]
        if not len(values):
            summary["metrics"][name] = None
            continue
        stats = {"mean": float(values.mean()), "std": float(values.std()),
                 "min": float(values.min()), "max": float(values.max())}
        for p in PERCENTILES:
            stats[f"p{p}"] = float(np.percentile(values, p))
        summary["metrics"][name] = stats
    return summary


def write_summary(summary: dict[str, Any], out_dir: Path) -> None:
    """summary.json, and summary.csv (one row per metric)."""
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    keys = ["mean", "std", "min", *(f"p{p}" for p in PERCENTILES), "max"]
    with (out_dir / "summary.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["metric", *keys])
        for name, stats in summary["metrics"].items():
            writer.writerow([name, *(repr(stats[k]) if stats else "" for k in keys)])
