"""Running a claims plan: one engine per controller FMU for every arm that runs it, each
outcome appended to ``runs.csv`` (and pushed to disk) as it arrives, ``--resume`` running only
what the table lacks after checking that the plan on disk is this one."""
from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.studies.engine import make_engine
from cosim.studies.results import ResultsTable, check_same_plan, check_table_free, row_metrics
from cosim.studies.study import RunBar, execute
from cosim.studies.worker import RunOutcome

from .plan import Plan

EXTRA_COLUMNS = ("arm", "run")
"""runs.csv's columns beside the study table's own: the arm's label and the run's index in
it (noise seed index + 1)."""
PLAN_FILE = "claims_plan.json"


@dataclass(frozen=True)
class RunRecord:
    """What the verdicts need of a run: complete or not, and its flat metrics."""

    status: str
    metrics: dict[str, float]


def open_table(plan: Plan, out: Path, resume: bool) -> tuple[ResultsTable, set[int]]:
    """runs.csv opened for appending, and the ids already done. A table on disk is refused
    unless resuming, and a resumed one must be of this plan (its fingerprint)."""
    out.mkdir(parents=True, exist_ok=True)
    table_path, plan_path = out / "runs.csv", out / PLAN_FILE
    fingerprint = plan.fingerprint()
    check_same_plan(plan_path, fingerprint, resume, "the claims study on disk planned other "
                    "runs (other claims, options, scenarios or FMUs)")
    check_table_free(table_path, resume)
    table = ResultsTable(table_path, [], resume=resume, extra=EXTRA_COLUMNS)
    labels = {t.run_id: arm.key.label for arm in plan.arms.values() for t in arm.tasks}
    for run_id, row in table.rows.items():
        if labels.get(run_id) != row["arm"]:
            table.close()
            raise ConfigError(f"{table_path}: run {run_id} on disk is of another arm than this "
                              f"plan's: use another --out")
    plan_path.write_text(json.dumps({"fingerprint": fingerprint, "runs": len(labels),
                                     "seeds": plan.seeds, "tunings": plan.tunings,
                                     "arms": [k.label for k in plan.arms]}, indent=2) + "\n",
                         encoding="utf-8")
    return table, set(table.rows)


def run_plan(plan: Plan, table: ResultsTable, done: set[int], workers: int | None,
             dask: str | None, progress: bool) -> dict[int, RunRecord]:
    """Every run of the plan not in ``done``, through one engine for every FMU; every run's
    record (those read back from the table included) by run id."""
    records = {run_id: _record(row) for run_id, row in table.rows.items()}
    where = {t.run_id: arm.key.label for arm in plan.arms.values() for t in arm.tasks}
    index = {t.run_id: k for arm in plan.arms.values() for k, t in enumerate(arm.tasks)}
    by_fmu: dict[str, list] = {}
    for arm in plan.arms.values():
        by_fmu.setdefault(arm.fmu, []).append(arm)
    total = sum(len(a.tasks) for a in plan.arms.values())
    bar = RunBar("claims", total, len(done), progress)
    # The arms of one FMU share its system; the FMUs' runs one after the other, so that a
    # worker rebuilds its instances about once per FMU.
    tasks = [replace(t, system=system) for system, arms in enumerate(by_fmu.values())
             for arm in arms for t in arm.tasks if t.run_id not in done]
    try:
        if tasks:
            first, *more = [arms[0].prepared.payload for arms in by_fmu.values()]
            with make_engine(first, workers, dask, more) as engine:
                outcomes = execute(engine, tasks, table, "claims", total, bar=bar,
                                   extra_of=lambda o: {"arm": where[o.run_id],
                                                       "run": index[o.run_id] + 1})
            records.update({o.run_id: _outcome_record(o) for o in outcomes})
    finally:
        bar.close()
    return records


def _outcome_record(outcome: RunOutcome) -> RunRecord:
    return RunRecord(outcome.status, dict(outcome.metrics))


def _record(row: dict[str, str]) -> RunRecord:
    return RunRecord(row["status"], row_metrics(row))
