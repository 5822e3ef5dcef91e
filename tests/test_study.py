"""Parameter studies and tuning, end to end over the built FMUs: the local spawn pool and a
Dask LocalCluster agree run for run; an interrupted study resumes to the same table; bad
study files are one-line errors before any run; the tuner improves on its start."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.master.system import load_system
from cosim.studies import worker as study_worker
from cosim.studies.results import read_table
from cosim.studies.worker import FMUBlob, RunTask, run_task

from fmu_helpers import build_stub_controller

SMALL = """
name = "small"
scenario = "disturbed"
duration = 0.6
plot_metrics = ["theta.iae", "Vp.peak_abs"]
[grid]
"IPBSMC.lambda_theta" = [2.0, 4.0]
"IPBSMC.gamma_theta" = {{ start = 0.002, stop = 0.006, num = 2 }}
{extra}
"""
MONTE_CARLO = """
[monte_carlo]
count = 3
seed = 7
[monte_carlo.parameters]
"Aero2Plant.Jp" = { distribution = "uniform", relative = 0.2 }
"Aero2Plant.Kyy" = { distribution = "normal", relative = 0.1 }
"""


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def study(fmu_dir: Path, file: Path, out: Path, *extra: str) -> int:
    return main(["study", str(file), "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--no-progress", *extra])


def comparable(path: Path) -> dict:
    table = read_table(path)
    table.pop("wall_time_s")
    return table


def assert_same_table(a: Path, b: Path) -> None:
    ta, tb = comparable(a), comparable(b)
    assert ta.keys() == tb.keys()
    for key in ta:
        if key in ("status", "error"):
            assert ta[key] == tb[key], key
        else:
            np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)


@pytest.fixture(scope="module")
def local_run(fmu_dir, tmp_path_factory) -> Path:
    """The small grid x Monte Carlo study (12 runs) on the local pool of 2 processes."""
    tmp = tmp_path_factory.mktemp("local")
    out = tmp / "out"
    assert study(fmu_dir, write(tmp, SMALL.format(extra=MONTE_CARLO)), out, "--workers", "2") == 0
    return out


def test_study_end_to_end_on_the_local_pool(local_run):
    table = read_table(local_run / "runs.csv")
    assert list(table["run_id"]) == list(range(12))
    assert table["status"] == ["complete"] * 12
    assert sorted(set(table["IPBSMC.lambda_theta"])) == [2.0, 4.0]
    assert sorted(set(table["IPBSMC.gamma_theta"])) == [0.002, 0.006]
    jp = table["Aero2Plant.Jp"]
    assert np.all((jp >= 0.0232 * 0.8) & (jp <= 0.0232 * 1.2))
    # Common random numbers: every grid point gets the same three Monte Carlo samples.
    np.testing.assert_array_equal(jp[:3], jp[3:6])
    assert len(set(jp[:3])) == 3
    summary = json.loads((local_run / "summary.json").read_text())
    assert summary["complete"] == 12 and summary["failed"] == 0
    assert (local_run / "heatmap_theta_iae.png").stat().st_size > 0
    with (local_run / "summary.csv").open() as handle:
        assert next(csv.reader(handle))[:2] == ["metric", "mean"]


def test_dask_local_cluster_agrees_run_for_run(fmu_dir, local_run, tmp_path):
    """The same study on a Dask LocalCluster (FMUs scattered as bytes): identical table."""
    out = tmp_path / "dask"
    assert study(fmu_dir, write(tmp_path, SMALL.format(extra=MONTE_CARLO)), out,
                 "--dask", "local", "--workers", "2") == 0
    assert_same_table(local_run / "runs.csv", out / "runs.csv")


def test_monte_carlo_alone_and_failed_runs_are_recorded(fmu_dir, tmp_path):
    """A run whose FMU rejects its parameters is recorded as failed with the message; the
    study goes on; a Monte Carlo-only study plots distributions."""
    text = """
name = "mc"
scenario = "undisturbed"
duration = 0.4
plot_metrics = ["psi.iae"]
[monte_carlo]
count = 6
seed = 2
[monte_carlo.parameters]
"Aero2Plant.Jy" = { distribution = "normal", mean = 0.0, std = 0.03 }
"""
    out = tmp_path / "out"
    assert study(fmu_dir, write(tmp_path, text), out, "--workers", "2") == 0
    table = read_table(out / "runs.csv")
    # Rejected: a yaw inertia that is not above the part of it that turns with pitch
    # (Jy_pitch = 0.0219 kg*m^2 of the aero2 set), a negative one included.
    rejected = table["Aero2Plant.Jy"] <= 0.0219
    assert rejected.any() and (~rejected).any()
    for status, error, bad in zip(table["status"], table["error"], rejected):
        assert (status == "failed") == bad
        if bad:
            assert "Jy" in error
    assert (out / "distribution_psi_iae.png").is_file()


def test_workers_reuse_their_instances(fmu_dir):
    """In one worker the FMUs are extracted and instantiated once; a reset instance gives
    exactly what a fresh one gives."""
    from cosim.scenarios.scenario import load_scenario
    spec = load_system()
    blobs = tuple(FMUBlob.read(name, fmu_dir / f"{name}.fmu") for name in spec.components)
    scenario = load_scenario("undisturbed").with_changes(duration=0.3)
    task = RunTask(0, {}, scenario, None, "gauss-seidel")
    try:
        first = run_task((spec, blobs), task)
        workspace = study_worker._WORKSPACE
        second = run_task((spec, blobs), task)
        assert study_worker._WORKSPACE is workspace and workspace.runs == 2
        study_worker._close_workspace()
        fresh = run_task((spec, blobs), task)
    finally:
        study_worker._close_workspace()
    assert first.status == second.status == fresh.status == "complete"
    assert first.metrics == second.metrics == fresh.metrics


def test_one_pool_runs_the_tasks_of_several_systems(fmu_dir):
    """One local pool for two systems (IPBSMC, and PID in its place), their tasks
    interleaved on two workers: every run gives exactly what its own system gives alone in
    this process, and the two systems give different runs (the test can tell them apart)."""
    from cosim.fmus.lookup import resolve_fmu
    from cosim.scenarios.scenario import load_scenario
    from cosim.studies.engine import make_engine

    ipbsmc, pid = load_system(), load_system()
    pid.replace_fmu("controller", "PID")
    payloads = [(spec, tuple(FMUBlob.read(name, resolve_fmu(spec.components[name], fmu_dir))
                             for name in spec.components)) for spec in (ipbsmc, pid)]
    scenario = load_scenario("undisturbed").with_changes(duration=0.3, controller_values={})
    tasks = [RunTask(k, {}, scenario, None, "gauss-seidel", system=k % 2) for k in range(6)]
    with make_engine(payloads[0], 2, None, payloads[1:]) as engine:
        outcomes = engine.map(tasks)
    try:
        alone = [run_task(payload, RunTask(0, {}, scenario, None, "gauss-seidel"))
                 for payload in payloads]
    finally:
        study_worker._close_workspace()
    assert [o.status for o in (*outcomes, *alone)] == ["complete"] * 8
    assert alone[0].metrics["theta.rmse"] != alone[1].metrics["theta.rmse"]
    for task, outcome in zip(tasks, outcomes):
        np.testing.assert_equal(outcome.metrics, alone[task.system].metrics)  # nan == nan


def _pool_workers(pid: int) -> list[int]:
    """The spawned pool workers among the children of ``pid`` (not its resource tracker)."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
            if b"spawn_main" in cmdline:
                found.append(int(child))
    return found


def _blocks_sigint(pid: int) -> bool:
    """Whether SIGINT is in the signal mask of ``pid``'s main thread (/proc SigBlk)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigBlk:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    raise AssertionError(f"no SigBlk for {pid}")


def test_pool_workers_begin_deaf_to_ctrl_c(fmu_dir):
    """A local pool's workers are born with SIGINT blocked (a Ctrl-C to the process group
    while a spawned worker imported printed its traceback), and the main process's SIGINT
    is not blocked after it started them."""
    from cosim.scenarios.scenario import load_scenario
    from cosim.studies.engine import make_engine

    spec = load_system()
    blobs = tuple(FMUBlob.read(name, fmu_dir / f"{name}.fmu") for name in spec.components)
    task = RunTask(0, {}, load_scenario("undisturbed").with_changes(duration=0.1), None,
                   "gauss-seidel")
    with make_engine((spec, blobs), 2, None) as engine:
        assert [o.status for o in engine.map([task, replace(task, run_id=1)])] == ["complete"] * 2
        workers = _pool_workers(os.getpid())
        assert workers and all(_blocks_sigint(pid) for pid in workers)
    assert not _blocks_sigint(os.getpid())


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


LONGER = SMALL.format(extra="").replace('"IPBSMC.lambda_theta" = [2.0, 4.0]',
                                        '"IPBSMC.lambda_theta" = { start = 1.0, stop = 8.0, num = 24 }'
                                        ).replace("duration = 0.6", "duration = 2.0")
"""48 runs of 2 s: long enough (about 2 s on 2 workers) to interrupt mid-way."""


def _study_process(fmu_dir: Path, file: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cosim", "study", str(file), "--out", str(out),
                             "--fmu-dir", str(fmu_dir), "--no-progress", "--no-plots",
                             "--workers", "2", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_rows(proc: subprocess.Popen, table: Path, rows: int) -> None:
    deadline = time.monotonic() + 120
    while _rows(table) < rows and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    assert proc.poll() is None, "the study ended before it could be interrupted"


@pytest.fixture(scope="module")
def reference(fmu_dir, tmp_path_factory) -> Path:
    """The longer study, uninterrupted."""
    tmp = tmp_path_factory.mktemp("reference")
    assert study(fmu_dir, write(tmp, LONGER), tmp / "out", "--workers", "2", "--no-plots") == 0
    return tmp / "out" / "runs.csv"


def test_a_killed_worker_does_not_stop_the_study(fmu_dir, tmp_path, reference):
    """SIGKILL to a pool worker mid-study: the pool is rebuilt, the runs it held are run
    again, the study completes with the table of an uninterrupted one."""
    file, out = write(tmp_path, LONGER), tmp_path / "out"
    proc = _study_process(fmu_dir, file, out)
    try:
        _wait_rows(proc, out / "runs.csv", 3)
        os.kill(_pool_workers(proc.pid)[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert_same_table(reference, out / "runs.csv")


def test_resume_after_the_main_process_is_killed(fmu_dir, tmp_path, reference):
    """SIGKILL to the study itself (a crashed machine, as far as it can tell): the rows on
    disk stay, even a last row cut short is dealt with, its workers exit by themselves, and
    --resume runs only the rest, to the table of an uninterrupted study."""
    file, out = write(tmp_path, LONGER), tmp_path / "out"
    proc = _study_process(fmu_dir, file, out)
    try:
        _wait_rows(proc, out / "runs.csv", 5)
        workers = _pool_workers(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() and Path(f"/proc/{w}/stat").read_text().split()[2] != "Z"
              for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(Path(f"/proc/{w}").exists() and Path(f"/proc/{w}/stat").read_text().split()[2] != "Z"
                   for w in workers), "orphaned pool workers"
    with (out / "runs.csv").open("a") as handle:
        handle.write("47,complete,,0.1,8.0")  # a row cut short, as by a crash mid-write
    done = _rows(out / "runs.csv") - 1
    assert 5 <= done < 48
    resumed = subprocess.run([sys.executable, "-m", "cosim", "study", str(file), "--out", str(out),
                              "--fmu-dir", str(fmu_dir), "--no-progress", "--no-plots",
                              "--workers", "2", "--resume"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{done} already done, {48 - done} to run" in resumed.stdout
    assert_same_table(reference, out / "runs.csv")


def test_ctrl_c_keeps_what_finished(fmu_dir, tmp_path):
    """SIGINT to the study: exit 130 with a line saying --resume, the finished rows on disk,
    the summary written, no pool worker left."""
    file, out = write(tmp_path, LONGER), tmp_path / "out"
    proc = _study_process(fmu_dir, file, out)
    try:
        _wait_rows(proc, out / "runs.csv", 3)
        workers = _pool_workers(proc.pid)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "--resume" in err
    assert 3 <= _rows(out / "runs.csv") and (out / "summary.json").is_file()
    assert not any(Path(f"/proc/{w}").exists() and Path(f"/proc/{w}/stat").read_text().split()[2] != "Z"
                   for w in workers)




def test_a_run_that_kills_its_worker_is_recorded_failed(fmu_dir, tmp_path):
    """One run whose FMU ends its process every time: recorded as failed ("worker process
    died"), every other run completes."""
    fmu = build_stub_controller(tmp_path, "CrashingController",
                                "with crash = 1 it ends its process in doStep, as a segfault would",
                                "        if self.crash > 0.5:\n            os._exit(3)")
    text = (f'name = "crash"\nscenario = "undisturbed"\nduration = 0.2\ncontroller = "{fmu}"\n'
            '[grid]\n"CrashingController.crash" = [0.0, 0.0, 1.0, 0.0, 0.0]\n')
    out = tmp_path / "out"
    assert main(["study", str(write(tmp_path, text)), "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--no-progress", "--no-plots", "--workers", "2"]) == 0
    table = read_table(out / "runs.csv")
    assert table["status"] == ["complete", "complete", "failed", "complete", "complete"]
    assert "worker process died" in table["error"][2]


def test_summary_percentiles_by_hand(tmp_path):
    """Five complete runs with theta.iae = 1..5 and one failed: p50 = 3, p25 = 2, p5 = 1.2,
    mean 3, counted 5 complete and 1 failed."""
    from cosim.studies.results import columns_of, summarize_table
    header = columns_of(["x"])
    path = tmp_path / "runs.csv"
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for run_id, value in enumerate([3.0, 1.0, 5.0, 2.0, 4.0]):
            row = dict.fromkeys(header, "nan") | {"run_id": run_id, "status": "complete",
                                                 "error": "", "x": run_id, "theta.iae": value}
            writer.writerow([row[c] for c in header])
        writer.writerow([5, "failed", "boom", 0.0, 5] + [""] * (len(header) - 5))
    summary = summarize_table(path)
    assert (summary["complete"], summary["failed"]) == (5, 1)
    stats = summary["metrics"]["theta.iae"]
    assert (stats["p50"], stats["p25"], stats["mean"], stats["min"], stats["max"]) == (3.0, 2.0, 3.0, 1.0, 5.0)
    assert stats["p5"] == pytest.approx(1.2)


def test_parameters_that_would_change_nothing_are_refused(fmu_dir, tmp_path, capsys):
    text = 'name = "x"\nscenario = "undisturbed"\n[grid]\n"disturbance.seed" = [1, 2]\n'
    assert study(fmu_dir, write(tmp_path, text), tmp_path / "out") == 2
    assert "has no disturbance" in capsys.readouterr().err


def test_boolean_parameter_grid(fmu_dir, tmp_path):
    text = ('name = "b"\nscenario = "disturbed"\nduration = 0.3\n'
            '[grid]\n"IPBSMC.use_sign" = [false, true]\n')
    out = tmp_path / "out"
    assert study(fmu_dir, write(tmp_path, text), out, "--workers", "1", "--no-plots") == 0
    table = read_table(out / "runs.csv")
    assert list(table["IPBSMC.use_sign"]) == [0.0, 1.0] and table["status"] == ["complete"] * 2
    assert table["Vp.total_variation"][1] > table["Vp.total_variation"][0]  # sign chatters


def test_existing_table_needs_resume(fmu_dir, local_run, tmp_path, capsys):
    file = write(tmp_path, SMALL.format(extra=MONTE_CARLO))
    assert study(fmu_dir, file, local_run) == 2
    assert "--resume" in capsys.readouterr().err
    changed = write(tmp_path, SMALL.format(extra=MONTE_CARLO).replace("seed = 7", "seed = 8"), "changed.toml")
    assert study(fmu_dir, changed, local_run, "--resume") == 2
    assert "other parameter values" in capsys.readouterr().err


@pytest.mark.parametrize("edit, named", [
    (('"IPBSMC.lambda_theta"', '"IPBSMC.lambda_thetaa"'), "IPBSMC.lambda_thetaa"),
    (('"IPBSMC.lambda_theta"', '"Plant.lambda_theta"'), "unknown component 'Plant'"),
    (("num = 2", "num = 0"), "grid.IPBSMC.gamma_theta.num"),
    (('{ start = 0.002, stop = 0.006, num = 2 }', '{ start = 0.006, stop = 0.002, step = 0.001 }'),
     "empty range"),
    (("count = 3", "count = -1"), "monte_carlo.count"),
    (('distribution = "uniform"', 'distribution = "cauchy"'), "distribution"),
    (('duration = 0.6', 'duration = 0.6\nspeed = 2'), "speed"),
    (('"theta.iae"', '"theta.iaee"'), "theta.iaee"),
    (("[2.0, 4.0]", "[]"), "empty list"),
])
def test_bad_study_file_is_one_line_before_any_run(fmu_dir, tmp_path, capsys, edit, named):
    text = SMALL.format(extra=MONTE_CARLO).replace(*edit)
    out = tmp_path / "out"
    assert study(fmu_dir, write(tmp_path, text), out) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and named in err, err
    assert not (out / "runs.csv").exists()


def test_tuner_improves_on_its_start_and_writes_a_gains_file(fmu_dir, tmp_path):
    text = """
name = "short_tune"
scenario = "realistic"
duration = 1.0
[parameters]
"IPBSMC.lambda_theta" = { low = 0.5, high = 12.0 }
"IPBSMC.lambda_psi" = { low = 0.5, high = 12.0 }
[objective]
iae = 1.0
effort = 1e-5
[optimizer]
maxiter = 2
population = 6
seed = 3
"""
    out = tmp_path / "tune"
    assert main(["tune", str(write(tmp_path, text)), "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--no-progress", "--workers", "2"]) == 0
    result = json.loads((out / "tune.json").read_text())
    assert result["best_objective"] < result["start_objective"]
    history = read_table(out / "history.csv")
    assert len(history["run_id"]) == result["evaluations"] > 1
    assert history["objective"][0] == pytest.approx(result["start_objective"])
    assert min(history["objective"]) == pytest.approx(result["best_objective"])
    assert (out / "convergence.png").is_file()
    # The gains file runs with the tuned values.
    run_out = tmp_path / "run"
    assert main(["run", "--scenario", "realistic", "--gains", str(out / "best_gains.toml"),
                 "--fmu-dir", str(fmu_dir), "--out", str(run_out), "--no-progress",
                 "--no-plots", "--step", "0.002"]) == 0
    values = json.loads((run_out / "realistic" / "metrics.json").read_text())["controller_values"]
    assert values["lambda_theta"] == pytest.approx(result["best"]["IPBSMC.lambda_theta"])
