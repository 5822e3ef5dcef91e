"""The plot worker (cosim/report/plot_worker.py): a forked process draws a run's figures,
the same files as drawing them here, and the parent copes when it fails or dies."""
import os
import signal

import numpy as np
import pytest

from cosim.master.recording import Layout
from cosim.report.plot_points import PlotPoints
from cosim.report.plot_worker import PlotWorker, draw_here, figures_of

NAMES = ["time", "theta", "psi", "theta_ref", "psi_ref", "theta_true", "psi_true", "theta_dot",
         "psi_dot", "theta_dot_true", "psi_dot_true", "Vp", "Vy", "dVp", "dVy"]


@pytest.fixture(scope="module")
def points():
    steps, h = 1500, 0.002
    p = PlotPoints()
    p.start(Layout(NAMES, {}, steps, 0.0, h))
    t = np.arange(steps) * h
    rng = np.random.default_rng(4)
    columns = {n: np.sin(t * (i + 1)) + 0.01 * rng.normal(size=steps) for i, n in enumerate(NAMES)}
    columns["time"] = t
    for start in range(0, steps, 250):
        p.add({n: v[start:start + 250] for n, v in columns.items()})
    p.close("complete")
    return p


def test_figures_of(points):
    assert figures_of(points, disturbed=True, lyapunov=True) == [
        "tracking", "errors", "voltages", "sensing", "disturbances"]  # no Lyapunov columns
    bare = PlotPoints()
    assert figures_of(bare, disturbed=False, lyapunov=False) == ["tracking", "errors", "voltages"]


def test_the_worker_draws_the_same_files(points, tmp_path):
    figures = figures_of(points, disturbed=True, lyapunov=False)
    here = [(f, tmp_path / f"here_{f}.png") for f in figures]
    there = [(f, tmp_path / f"{f}.png") for f in figures]
    draw_here("case", points, here)
    with PlotWorker.start() as worker:
        worker.submit("case", points, there)
        assert worker.wait() == [path for _, path in there]
        # a second run on the same worker
        worker.submit("case", points, there[:1])
        assert worker.wait() == [there[0][1]]
    for (_, a), (_, b) in zip(here, there):
        assert a.read_bytes() == b.read_bytes()
    assert not list(tmp_path.glob(".*partial*"))


def test_a_failed_figure_is_one_line_and_the_worker_goes_on(points, tmp_path):
    with PlotWorker.start() as worker:
        worker.submit("case", points, [("tracking", tmp_path / "a.png"),
                                       ("no_such_figure", tmp_path / "b.png")])
        with pytest.raises(RuntimeError, match="plots of case could not be drawn: KeyError"):
            worker.wait()
        worker.submit("case", points, [("errors", tmp_path / "c.png")])
        assert worker.wait() == [tmp_path / "c.png"]
    assert (tmp_path / "c.png").stat().st_size > 0


def test_ctrl_c_does_not_end_it_and_a_dead_worker_is_drawn_for(points, tmp_path):
    with PlotWorker.start() as worker:
        pid = worker._process.pid
        os.kill(pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
        os.kill(pid, signal.SIGTERM)
        worker.submit("case", points, [("tracking", tmp_path / "a.png")])
        assert worker.wait() == [tmp_path / "a.png"]
        os.kill(pid, signal.SIGKILL)
        worker._process.join()
        worker.submit("case", points, [("voltages", tmp_path / "v.png")])
        assert worker.wait() == [tmp_path / "v.png"]  # drawn here instead
    assert (tmp_path / "v.png").stat().st_size > 0


def test_the_worker_leaves_when_closed():
    worker = PlotWorker.start()
    worker.close()
    assert worker._process.exitcode == 0
