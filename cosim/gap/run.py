"""Running the gap study's configurations: one engine for every run, each outcome appended to
``runs.csv`` (and pushed to disk) as it arrives; ``--resume`` takes the runs the table holds,
after checking that the plan on disk is this one and that each row is the run planned under
its id (the optimiser proposes the same points again from the same scores)."""
from __future__ import annotations

import json
import math
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.report.metrics import METRIC_NAMES
from cosim.studies.engine import Engine
from cosim.studies.results import ResultsTable, check_same_plan, check_table_free
from cosim.studies.study import RunBar, execute

from .figures import Figures, figures_of
from .plan import Config, GapPlan

EXTRA_COLUMNS = ("config", "case", "phase")
"""runs.csv's columns beside the study table's own."""
PLAN_FILE = "gap_plan.json"


class GapRuns:
    """runs.csv opened for appending, and the runs of configurations through an engine."""

    def __init__(self, plan: GapPlan, out: Path, resume: bool) -> None:
        self.plan = plan
        out.mkdir(parents=True, exist_ok=True)
        table_path, plan_path = out / "runs.csv", out / PLAN_FILE
        fingerprint = plan.fingerprint()
        check_same_plan(plan_path, fingerprint, resume, "the gap study on disk planned other "
                        "runs (other terms, budget, scenarios or FMUs)")
        check_table_free(table_path, resume)
        self.table = ResultsTable(table_path, plan.names, resume=resume, extra=EXTRA_COLUMNS)
        plan_path.write_text(json.dumps({"fingerprint": fingerprint,
                                         "terms": str(plan.spec.source)}, indent=2) + "\n",
                             encoding="utf-8")
        self.engine: Engine | None = None
        self.bar: RunBar | None = None

    def use(self, engine: Engine, bar: RunBar) -> None:
        """Run what is missing on ``engine``, counted on ``bar`` (the table is opened, and
        checked, before any worker starts)."""
        self.engine, self.bar = engine, bar

    def figures(self, configs: list[tuple[Config, int]]) -> list[dict[str, Figures]]:
        """Each configuration's figures per case, its runs from the given first id; the runs
        the table lacks are made (all configurations' at once, in parallel)."""
        planned = [(config, self.plan.tasks(config, first)) for config, first in configs]
        missing, labels = [], {}
        for config, tasks in planned:
            for task, case, phase in tasks:
                labels[task.run_id] = {"config": config.label, "case": case, "phase": phase}
                row = self.table.rows.get(task.run_id)
                if row is None:
                    missing.append(task)
                elif not _same_run(row, task.values, labels[task.run_id]):
                    raise ConfigError(f"{self.table.path}: run {task.run_id} on disk is not the "
                                      f"run this study plans under that id: use another --out")
        if missing:
            execute(self.engine, missing, self.table, "gap", len(missing), bar=self.bar,
                    extra_of=lambda o: labels[o.run_id])
        return [self._figures(tasks) for _, tasks in planned]

    def _figures(self, tasks) -> dict[str, Figures]:
        by_case: dict[str, list[dict[str, float]]] = {}
        for task, case, _ in tasks:
            row = self.table.rows[task.run_id]
            scenario = self.plan.cases[case].scenario
            metrics = ({n: _number(row[n]) for n in METRIC_NAMES}
                       if row["status"] == "complete" else None)
            by_case.setdefault(case, []).append(figures_of(metrics, scenario.duration))
        return {case: Figures.of(runs) for case, runs in by_case.items()}

    def close(self) -> None:
        self.table.close()


def _number(text: str) -> float:
    return float(text) if text not in ("", "nan") else math.nan


def _same_run(row: dict[str, str], values: dict[str, float], labels: dict[str, object]) -> bool:
    return (all(row[k] == str(v) for k, v in labels.items())
            and all(math.isclose(float(row[n]), float(v), rel_tol=1e-12, abs_tol=1e-300)
                    for n, v in values.items()))
