"""A comparison's runs on disk: ``runs.csv`` in the output folder, each run appended (and
pushed to disk) as it finishes, so that an interrupted comparison keeps every run it
finished, and ``--resume`` runs only what the table lacks, after checking that the plan on
disk (``compare_plan.json``, its fingerprint) is this one."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from cosim.exceptions import ConfigError
from cosim.studies.results import ResultsTable, check_same_plan, check_table_free, row_metrics
from cosim.studies.worker import RunOutcome

EXTRA_COLUMNS = ("case", "controller", "tuning", "run")
"""runs.csv's columns beside the study table's own: which arm a run is of, and its index
in the arm (the noise seed or plant draw)."""
PLAN_FILE = "compare_plan.json"

Label = tuple[str, str, str, int]
"""(case, controller, tuning label, run index) of one run."""


def plan_fingerprint(parts: list) -> str:
    """What a resumed comparison must share with the one on disk (``parts``: plain data, the
    options and every arm's scenario, system, FMUs and run values)."""
    return hashlib.sha256(repr(parts).encode("utf-8")).hexdigest()


def open_runs(out: Path, labels: dict[int, Label], fingerprint: str,
              resume: bool) -> tuple[ResultsTable, dict[int, RunOutcome]]:
    """runs.csv opened for appending, and the runs already in it (their status and
    metrics) by run id. A table on disk is refused unless resuming, and a resumed one must
    be of this plan."""
    out.mkdir(parents=True, exist_ok=True)
    table_path, plan_path = out / "runs.csv", out / PLAN_FILE
    check_same_plan(plan_path, fingerprint, resume, "the comparison on disk planned other runs "
                    "(other controllers, cases, seeds, tunings, durations or FMUs)")
    check_table_free(table_path, resume)
    table = ResultsTable(table_path, [], resume=resume, extra=EXTRA_COLUMNS)
    done = {}
    for run_id, row in table.rows.items():
        label = labels.get(run_id)
        if label is None or (row["case"], row["controller"], row["tuning"]) != label[:3]:
            table.close()
            raise ConfigError(f"{table_path}: run {run_id} on disk is of another arm than this "
                              f"plan's: use another --out")
        done[run_id] = RunOutcome(run_id, {}, row["status"], row["error"],
                                  metrics=row_metrics(row))
    plan_path.write_text(json.dumps({"fingerprint": fingerprint, "runs": len(labels)}, indent=2)
                         + "\n", encoding="utf-8")
    return table, done


def extra_columns(label: Label) -> dict[str, object]:
    """The EXTRA_COLUMNS cells of a run."""
    return dict(zip(EXTRA_COLUMNS, label))
