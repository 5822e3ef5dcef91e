"""The command line ends on SIGINT and SIGTERM with one line and exit 130 / 143, even when
it was started with SIGINT ignored, as a shell starts its background jobs (``cmd &`` in a
script: ``kill -INT`` was then ignored by every command)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.master.results_file import read_result_csv
from cosim.scenarios.scenario import SCENARIO_DIR

BOUND = 300.0
"""s: only a bound on a hung command; every wait is on a file the command writes."""


def _started_in_the_background(arguments: list[str]) -> subprocess.Popen:
    # preexec_fn: SIGINT ignored before exec, inherited as a background job's is
    return subprocess.Popen([sys.executable, "-m", "cosim", *arguments],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))


def _wait_for_lines(path: Path, lines: int, process: subprocess.Popen) -> None:
    end = time.monotonic() + BOUND
    while True:
        try:
            if path.read_bytes().count(b"\n") >= lines:
                return
        except FileNotFoundError:
            pass
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < end, f"{path} never had {lines} lines"
        time.sleep(0.02)


def _stop(process: subprocess.Popen, signum: int) -> tuple[int, str]:
    process.send_signal(signum)
    try:
        _, err = process.communicate(timeout=BOUND)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    return process.returncode, err


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_run_started_with_sigint_ignored_stops_on_it(fmu_dir, tmp_path, signum, status):
    text = (SCENARIO_DIR / "undisturbed.toml").read_text()
    scenario = tmp_path / "undisturbed.toml"  # the run's folder is <out>/undisturbed
    scenario.write_text(text.replace("duration = 30.0", "duration = 600.0"))
    master = _started_in_the_background(["run", "--scenario", str(scenario), "--fmu-dir",
                                         str(fmu_dir), "--out", str(tmp_path / "out"),
                                         "--no-progress", "--no-plots"])
    results = tmp_path / "out" / "undisturbed" / "results.csv"
    _wait_for_lines(results, 600, master)
    code, err = _stop(master, signum)
    assert code == status, err
    assert "Traceback" not in err
    columns, file_status = read_result_csv(results)
    assert file_status.startswith("incomplete") and 0 < len(columns["time"]) < 300_000


def test_a_study_started_with_sigint_ignored_stops_on_it(fmu_dir, tmp_path):
    out = tmp_path / "study"
    master = _started_in_the_background(["study", "lambda_gamma_grid", "--fmu-dir", str(fmu_dir),
                                         "--out", str(out), "--no-progress", "--no-plots",
                                         "--workers", "1"])
    _wait_for_lines(out / "runs.csv", 2, master)  # the header and a first run
    code, err = _stop(master, signal.SIGINT)
    assert code == 130, err
    assert "Traceback" not in err and "--resume" in err
    # its summary is of the runs done, and says it is not the study's (4 of 50 once looked whole)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planned"] == 20 and summary["unfinished"] is True
    assert summary["interrupted"] == "interrupted" and 1 <= summary["runs"] < 20


def test_an_interrupted_study_draws_no_plots(fmu_dir, tmp_path):
    """SIGTERM to a study that would draw its plots: it stops without drawing them (they
    took two seconds after the signal; a command ends within one), says so, and keeps its
    summary."""
    out = tmp_path / "study"
    master = _started_in_the_background(["study", "lambda_gamma_grid", "--fmu-dir", str(fmu_dir),
                                         "--out", str(out), "--no-progress", "--workers", "1"])
    _wait_for_lines(out / "runs.csv", 2, master)
    master.send_signal(signal.SIGTERM)
    printed, err = master.communicate(timeout=BOUND)
    assert master.returncode == 143, err
    assert "plots not drawn: interrupted" in printed
    assert not list(out.glob("*.png"))
    assert json.loads((out / "summary.json").read_text())["unfinished"] is True


def test_ctrl_c_to_a_studys_process_group_prints_no_traceback(fmu_dir, tmp_path):
    """Ctrl-C reaches the main process and its pool workers alike (the terminal signals the
    whole group), here as the workers start: one line, exit 130, no worker's traceback."""
    out = tmp_path / "study"
    master = subprocess.Popen([sys.executable, "-m", "cosim", "study", "lambda_gamma_grid",
                               "--fmu-dir", str(fmu_dir), "--out", str(out), "--no-progress",
                               "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, start_new_session=True)
    try:
        _wait_for_lines(out / "runs.csv", 1, master)  # the header: the pool starts now
        os.killpg(master.pid, signal.SIGINT)
        _, err = master.communicate(timeout=BOUND)
    finally:
        if master.poll() is None:
            master.kill()
            master.communicate()
    assert master.returncode == 130, err
    assert "Traceback" not in err and "leaked" not in err, err


# Sends SIGINT to itself while `cosim.cli` is being imported, from an import hook: at a
# known point of the imports, with no timing.
_SIGNAL_DURING_IMPORTS = """
import importlib.abc, os, runpy, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell starts a background job
class Interrupt(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "cosim.cli":
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, Interrupt())
sys.argv = ["cosim", "--help"]
runpy.run_module("cosim", run_name="__main__", alter_sys=True)
"""


def test_kill_int_while_the_command_line_imports_is_not_lost():
    """A `kill -INT` to a background command in its first half second (its imports) ends
    it with one line and 130; it was dropped (the SIGINT it inherited ignored was taken
    back only later), and the command ran to its end with exit 0."""
    done = subprocess.run([sys.executable, "-c", _SIGNAL_DURING_IMPORTS], capture_output=True,
                          text=True, timeout=BOUND)
    assert done.returncode == 130, (done.stdout[-500:], done.stderr)
    assert done.stderr.strip() == "error: interrupted"


def test_ctrl_c_while_the_commands_register_is_one_line(monkeypatch, capsys):
    """Ctrl-C in make_parser (the commands registering: 38 lines of traceback once)."""
    import cosim.cli as cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "make_parser", interrupted)
    assert cli.main(["run", "--help"]) == 130
    assert capsys.readouterr().err.strip() == "error: interrupted"
