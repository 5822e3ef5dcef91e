"""Memory that must not grow with use (issue 25 item 5): an instantiate/free cycle of an FMU
leaves no class, module or sys.path entry behind, and a study's main process does not keep
its runs. Counted (objects, entries, traced bytes over many cycles), never timed; the
figures in RSS are benchmarks/instance_leak.py's and benchmarks/study_memory.py's."""
from __future__ import annotations

import gc
import math
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import pytest

from cosim.report.metrics import METRIC_NAMES
from cosim.studies import study as study_module
from cosim.studies.worker import RunOutcome

from test_study import study, write

CYCLES = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

md = read_model_description(sys.argv[1])
unzip = extract(sys.argv[1])
identifier = md.coSimulation.modelIdentifier


def cycle(count):
    for i in range(count):
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName=f"i{i}",
                          modelIdentifier=identifier)
        slave.instantiate()
        slave.freeInstance()
        slave.freeLibrary()


def census():
    gc.collect()
    classes = sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == identifier)
    module = sys.modules[sys.argv[2]]
    return classes, len(sys.path), len(sys.modules), sys.getrefcount(module.__dict__)


cycle(3)
before = census()
cycle(60)
after = census()
print(*before, *after)
"""


@pytest.mark.parametrize("name, module", [("IPBSMC", "ipbsmc_slave"),
                                          ("Aero2Plant", "aero2plant_slave")])
def test_an_instantiate_free_cycle_leaves_nothing_behind(built_fmus, name, module):
    # In a process of its own: the census counts this FMU's classes and sys.path alone.
    proc = subprocess.run([sys.executable, "-c", CYCLES, str(built_fmus[name].path), module],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    classes0, path0, modules0, refs0, classes1, path1, modules1, refs1 = map(
        int, proc.stdout.split())
    assert classes1 == classes0  # pythonfmu kept one more per instantiation
    assert path1 == path0  # pythonfmu put the resources folder on sys.path once more each time
    assert modules1 == modules0
    # pythonfmu's findClass releases a reference to the slave module's namespace that it
    # does not own: without the stand-in's reference it would be freed under the module.
    assert refs1 == refs0


class _InstantEngine:
    """An engine whose runs finish at once, with every metric: what the main process does
    per run (table, progress, outcomes), without the FMUs."""

    workers = 1

    def __init__(self, marks: dict[int, int]) -> None:
        self.marks = marks
        self.traced: dict[int, int] = {}

    def run(self, tasks):
        for count, task in enumerate(tasks):
            if count in self.marks.values():
                gc.collect()
                self.traced[count] = tracemalloc.get_traced_memory()[0]
            yield RunOutcome(task.run_id, task.values, "complete",
                             metrics={name: 0.1 * count for name in METRIC_NAMES},
                             wall_time=0.01, worker="host:1")

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        pass


def test_a_study_main_process_does_not_keep_its_runs(fmu_dir, tmp_path, monkeypatch):
    # Before: every row's cells (about 9 KB) in the table and every outcome (about 5 KB)
    # in a list, to the end of the study.
    marks = {"early": 150, "late": 750}
    engine = _InstantEngine(marks)
    monkeypatch.setattr(study_module, "make_engine", lambda *args: engine)
    text = textwrap.dedent("""
        name = "many"
        scenario = "undisturbed"
        duration = 0.1
        plot_metrics = ["theta.iae"]
        [grid]
        "IPBSMC.lambda_theta" = { start = 1.0, stop = 8.0, num = 800 }
        """)
    tracemalloc.start()
    try:
        assert study(fmu_dir, write(tmp_path, text), tmp_path / "out", "--no-plots") == 0
    finally:
        tracemalloc.stop()
    runs = marks["late"] - marks["early"]
    growth = (engine.traced[marks["late"]] - engine.traced[marks["early"]]) / runs
    assert growth < 1500, f"{growth:.0f} B kept per run"
    rows = (tmp_path / "out" / "runs.csv").read_text().splitlines()
    assert len(rows) == 801 and not math.isnan(float(rows[-1].split(",")[-1]))


def test_a_table_that_keeps_no_rows_still_knows_what_is_done(tmp_path):
    from cosim.studies.results import ResultsTable

    table = ResultsTable(tmp_path / "runs.csv", ["a"], resume=False, keep_rows=False)
    table.add(RunOutcome(3, {"a": 1.0}, "complete", metrics={}))
    assert table.done_ids() == {3} and table.rows == {}
    table.close()
    again = ResultsTable(tmp_path / "runs.csv", ["a"], resume=True, keep_rows=False)
    assert again.done_ids() == {3}
    again.close()
    assert Path(tmp_path / "runs.csv").read_text().count("\n") == 2
