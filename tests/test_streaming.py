"""Results streamed to disk as the run goes: results.csv says ``incomplete`` until its last
row is on disk, holds every chunk recorded before a kill, and a run's memory does not grow
with its length. The files through :class:`ResultFile` in-process, then ``python -m cosim
run`` killed with SIGKILL mid-run, and the peak RSS of a short and a long run."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.master.native.loop import CHUNK
from cosim.master.recording import Layout
from cosim.master.results_file import STATUS_BYTES, ResultFile, read_result_csv
from cosim.master.runner import run_scenario
from cosim.report.plot_points import MAX_POINTS, PlotPoints
from cosim.scenarios.scenario import SCENARIO_DIR, load_scenario


def _scenario_file(tmp_path: Path, name: str, duration: float) -> Path:
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    assert "duration = 30.0" in text
    path = tmp_path / f"{name}.toml"  # the same name: the run's folder is <out>/<name>
    path.write_text(text.replace("duration = 30.0", f"duration = {duration}"))
    return path


def _chunk(begin: int, end: int) -> dict[str, np.ndarray]:
    k = np.arange(begin, end, dtype=float)
    return {"time": k * 0.002, "theta": np.sin(k), "Vp": np.where(k % 7 == 0, np.inf, k)}


def test_a_result_file_says_incomplete_until_closed_and_holds_each_chunk_at_once(tmp_path):
    path = tmp_path / "results.csv"
    sink = ResultFile(path)
    sink.start(Layout(["time", "theta", "Vp"], {"time": "s", "theta": "rad", "Vp": "V"},
                      1000, 0.0, 0.002))
    columns, status = read_result_csv(path)
    assert status.startswith("incomplete") and len(columns["time"]) == 0
    sink.add(_chunk(0, 250))
    sink.add(_chunk(250, 300))
    columns, status = read_result_csv(path)  # nothing closed, nothing flushed by hand
    assert status.startswith("incomplete") and len(columns["time"]) == 300
    assert np.array_equal(columns["theta"], np.sin(np.arange(300.0)))  # repr: exact floats
    assert np.array_equal(columns["Vp"], _chunk(0, 300)["Vp"])  # inf as such
    sink.close("complete")
    columns, status = read_result_csv(path)
    assert status == "complete" and len(columns["time"]) == 300


def test_a_long_status_is_cut_to_its_line_and_a_cut_short_last_row_is_left_out(tmp_path):
    path = tmp_path / "results.csv"
    sink = ResultFile(path)
    sink.start(Layout(["time", "theta", "Vp"], {}, 10, 0.0, 0.002))
    sink.add(_chunk(0, 10))
    sink.close("incomplete: " + "x" * 5000)
    first = path.read_bytes().split(b"\n", 1)[0]
    assert len(first) == STATUS_BYTES and first.endswith(b"...")
    with path.open("ab") as handle:
        handle.write(b"0.02,0.5")  # what a kill in the middle of a write could leave
    columns, status = read_result_csv(path)
    assert status.startswith("incomplete: xxx") and len(columns["time"]) == 10


def test_the_sinks_thread_keeps_order_and_raises_its_first_error_of_any_kind():
    """Jobs run in order; a job that raises (of any kind, not only OSError) stops those after
    it, and the error reaches the next submit and close, so a failed sink is never taken for
    a finished one."""
    from cosim.master.recording import JobThread

    done = []
    jobs = JobThread("test")
    for i in range(100):
        jobs.submit(lambda i=i: done.append(i))
    jobs.submit(lambda: 1 / 0)
    jobs.submit(lambda: done.append("after"))
    with pytest.raises(ZeroDivisionError):
        jobs.close()
    assert done == list(range(100))
    with pytest.raises(ZeroDivisionError):
        jobs.submit(lambda: None)


def test_a_full_disk_mid_run_leaves_the_rows_written_marked_incomplete(fmu_dir, tmp_path):
    """A file size limit of 2 MB (what a full disk does to a write: EFBIG, here without
    filling a real disk): the run stops with one line and exit 1, results.csv keeps the
    rows that fit, marked incomplete with the reason, and metrics.json says so."""
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (2 * 2**20, 2 * 2**20))

    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "undisturbed",
                           "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                           "--no-plots"], capture_output=True, text=True, preexec_fn=limit)
    assert proc.returncode == 1, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "could not be written" in errors[0] and "Traceback" not in proc.stderr
    columns, status = read_result_csv(out / "undisturbed" / "results.csv")
    assert status.startswith("incomplete: the results could not be written")
    assert 1000 < len(columns["time"]) < 15000
    assert np.array_equal(columns["time"], np.arange(len(columns["time"])) * 0.002)
    summary = json.loads((out / "undisturbed" / "metrics.json").read_text())
    # steps_recorded: the steps every sink took (metrics.json's figures are of those); the
    # chunk the write failed in may have left some of its rows in the file before the error.
    recorded = summary["steps_recorded"]
    assert summary["complete"] is False and recorded <= len(columns["time"]) < recorded + CHUNK


def _rows_on_disk(path: Path) -> int:
    try:
        return max(path.read_bytes().count(b"\n") - 2, 0)  # status and header lines
    except FileNotFoundError:
        return 0


def test_a_run_killed_mid_way_leaves_every_flushed_step_marked_incomplete(fmu_dir, tmp_path):
    """SIGKILL once results.csv holds 2,000 rows (the file is watched, no fixed delay):
    the file says incomplete, holds whole chunks of rows (at least those seen before the
    kill), its rows are the run's (equal to a short run of the same scenario), and no
    metrics.json claims anything."""
    out = tmp_path / "out"
    scenario = _scenario_file(tmp_path, "undisturbed", 600.0)
    master = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--scenario", str(scenario),
                               "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                               "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    results = out / "undisturbed" / "results.csv"
    try:
        deadline = time.monotonic() + 300  # only a bound on a hung run: the wait is on the file
        while (seen := _rows_on_disk(results)) < 2000:
            assert master.poll() is None, master.communicate()
            assert time.monotonic() < deadline, "no rows written"
            time.sleep(0.01)
        os.kill(master.pid, signal.SIGKILL)
        master.wait(timeout=30)
    finally:
        if master.poll() is None:
            master.kill()
            master.wait()
    assert master.returncode == -signal.SIGKILL
    columns, status = read_result_csv(results)
    rows = len(columns["time"])
    assert status.startswith("incomplete") and seen <= rows < 300_000
    assert rows % CHUNK == 0  # chunks are written whole
    assert np.array_equal(columns["time"], np.arange(rows) * 0.002)
    assert not (out / "undisturbed" / "metrics.json").exists()
    (tmp_path / "short").mkdir()
    short = run_scenario(load_scenario(str(_scenario_file(tmp_path / "short", "undisturbed", 2.0))),
                         fmu_dir=fmu_dir, progress=False)
    for name, values in short.columns.items():
        assert np.array_equal(columns[name][:len(values)], values), name


def _peak_rss_mib(fmu_dir: Path, scenario: Path, out: Path) -> float:
    # It leaves as the command line does (cosim.cli.console_main), without the interpreter's
    # teardown, which pythonfmu's libraries race at exit ("corrupted double-linked list", seen
    # once in a CI run after the run had printed its results).
    code = ("import os, resource, sys\nfrom cosim.cli import main\ncode = main(sys.argv[1:])\n"
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, flush=True)\n"
            "os._exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", code, "run", "--scenario", str(scenario),
                           "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                           "--no-plots"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return int(proc.stdout.strip().splitlines()[-1]) / 1024


def test_memory_does_not_grow_with_the_simulated_time(fmu_dir, tmp_path):
    """60 s and 240 s of the disturbed lab case: holding every step cost 344 bytes per step
    (31 MB more for the longer run); streamed, the peaks differ by under 1 MB here. (The
    plots draw a bounded number of points, tested below; benchmarks/run_memory.py prints
    300 s against 1200 s with them.)"""
    peaks = {}
    for duration in (60.0, 240.0):
        folder = tmp_path / f"d{duration:g}"
        folder.mkdir()
        peaks[duration] = _peak_rss_mib(fmu_dir, _scenario_file(folder, "disturbed", duration),
                                        folder / "out")
        summary = json.loads((folder / "out" / "disturbed" / "metrics.json").read_text())
        assert summary["complete"] and summary["steps_recorded"] == duration / 0.002
    print(f"peak RSS: {peaks}")
    assert peaks[240.0] - peaks[60.0] < 4.0, peaks


@pytest.mark.parametrize("steps, chunk", [(1000, 250), (MAX_POINTS * 7 + 13, 250), (50_001, 999)])
def test_plot_points_are_bounded_and_keep_each_bins_extremes(steps, chunk):
    """Fed in chunks, a line keeps at most MAX_POINTS points (every sample when it has no
    more), in time order, and the run's own minimum and maximum are among them."""
    rng = np.random.default_rng(1)
    t = np.arange(steps) * 0.002
    v = np.cumsum(rng.standard_normal(steps))
    names = ["time", "theta_ref", "psi_ref", "theta", "psi", "Vp", "Vy"]
    points = PlotPoints()
    points.start(Layout(names, {}, steps, 0.0, 0.002))
    for begin in range(0, steps, chunk):
        part = slice(begin, begin + chunk)
        points.add({"time": t[part], "theta_ref": np.zeros_like(t[part]), "psi_ref": v[part],
                    "theta": v[part], "psi": v[part], "Vp": v[part], "Vy": v[part]})
    points.close("complete")
    times, values = points.line("Vp")
    assert len(times) <= MAX_POINTS + 2 and np.all(np.diff(times) >= 0)
    assert values.max() == v.max() and values.min() == v.min()
    if steps <= MAX_POINTS:
        assert np.array_equal(values, v)
    assert np.all(points.line("e_psi")[1] == 0.0)  # the error line: psi - psi_ref


class _TimedSlave:
    """The two calls the timing observer makes, replaying given values (a unit test of the
    observer's arithmetic; the real device slave is in tests/test_hil_runs.py)."""

    def __init__(self, values):
        from types import SimpleNamespace

        from cosim.hil.device import TIMING_LOCALS
        self.variables = {n: SimpleNamespace(value_reference=i) for i, n in enumerate(TIMING_LOCALS)}
        self.replay = iter(values)

    def get_reals(self, vrs, out):
        out[0], out[1] = next(self.replay)

    def get_values(self, names):
        return dict.fromkeys(names, 0)


def test_timing_percentiles_from_bins_by_hand():
    """Lateness: 50 steps at 0.5 us, 49 at 3.2 ms, one at 50 ms: median in the first 1 us
    bin (reported as its upper edge, 1 us), 99th percentile in the 3.200-3.201 ms bin (3.201
    ms), max exact. Round trip beyond the 0.1 s range on half the steps: those percentiles
    are the maximum. Memory: a fixed 10,901 bins per figure, whatever the run's length."""
    from cosim.master.observers import TimingRecorder

    lateness = [0.5e-6] * 50 + [3.2e-3 + 1e-7] * 49 + [0.05]
    round_trip = [1e-4] * 40 + [0.5] * 60
    timing = TimingRecorder(_TimedSlave(zip(lateness, round_trip)))
    for k in range(100):
        timing(k, k * 0.002)
    report = timing.report(0.002)
    assert report["steps"] == 100 and timing.counts.shape == (2, 10901)
    assert report["lateness"]["median_s"] == pytest.approx(1e-6)
    assert report["lateness"]["p99_s"] == pytest.approx(3.201e-3)
    assert report["lateness"]["max_s"] == 0.05
    assert report["round_trip"]["median_s"] == report["round_trip"]["max_s"] == 0.5


def test_a_sink_failing_on_the_thread_at_the_last_chunk_leaves_the_file_incomplete(tmp_path):
    """A device run's sinks run on a thread; when one fails on the run's last chunk the loop
    has nothing left to submit, so only close learns of it: the results file must then say
    incomplete (with the reason), never complete, and close raises the error."""
    import ctypes
    from types import SimpleNamespace

    from cosim.master.recording import Recorder

    class FailsOnSecondChunk:
        def __init__(self):
            self.chunks = 0

        def start(self, layout):
            pass

        def add(self, chunk):
            self.chunks += 1
            if self.chunks == 2:
                raise OSError(28, "No space left on device")

        def close(self, status):
            pass

    frame = (ctypes.c_double * 2)(0.0, 0.0)
    port = SimpleNamespace(name="P", input_names=["u"], output_names=["y"],
                           slave=SimpleNamespace(variables={"u": SimpleNamespace(unit="V"),
                                                            "y": SimpleNamespace(unit="rad")}))
    system = SimpleNamespace(spec=SimpleNamespace(connections=[], plant="P"), ports={"P": port},
                             ordered_ports=lambda: [port], frame=frame, frame_size=2)
    path = tmp_path / "results.csv"
    recorder = Recorder(system, 20, 0.0, 0.002, [FailsOnSecondChunk(), ResultFile(path)],
                        device_timing=object(), chunk=10, background=True)
    for begin in (0, 10):
        recorder.buffer[:] = begin
        recorder.commit(begin, begin + 10)
    with pytest.raises(OSError, match="No space"):
        recorder.close("complete")
    columns, status = read_result_csv(path)
    assert status.startswith("incomplete: the results could not be written")
    assert len(columns["time"]) == 10  # the chunk before the failure, nothing after it
