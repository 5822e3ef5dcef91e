"""One run, one folder: a run claims ``<out>/<scenario>/`` for its whole length, so a second
run into it is refused in one line naming the holder (two runs used to mix their files);
a folder that is a symbolic link is refused, and what it points to is left as it was; the
claim goes with its holder, however the holder ends."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.report.run_folder import LOCK_FILE, RunFolder
from cosim.scenarios.scenario import SCENARIO_DIR


def short_run(fmu_dir: Path, tmp_path: Path, out: Path) -> list[str]:
    text = (SCENARIO_DIR / "undisturbed.toml").read_text()
    assert "duration = 30.0" in text
    scenario = tmp_path / "undisturbed.toml"
    scenario.write_text(text.replace("duration = 30.0", "duration = 0.2"))
    return ["run", "--scenario", str(scenario), "--fmu-dir", str(fmu_dir), "--out", str(out),
            "--no-plots", "--no-progress"]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_a_second_run_into_a_held_folder_is_refused(fmu_dir, tmp_path, capsys):
    out = tmp_path / "out"
    args = short_run(fmu_dir, tmp_path, out)
    with RunFolder(out / "undisturbed"):
        assert main(args) == 2
        err = one_error_line(capsys)
        assert "another run is writing this folder" in err and f"pid {os.getpid()}" in err
        assert not (out / "undisturbed" / "results.csv").exists()
    assert main(args) == 0  # released
    assert (out / "undisturbed" / "results.csv").is_file()


def test_a_symlinked_run_folder_is_refused_and_its_target_left_alone(fmu_dir, tmp_path, capsys):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "hil_report.json").write_text("a lab's report\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "undisturbed").symlink_to(target)
    assert main(short_run(fmu_dir, tmp_path, out)) == 2
    assert "a symbolic link" in one_error_line(capsys)
    assert (target / "hil_report.json").read_text() == "a lab's report\n"
    assert sorted(p.name for p in target.iterdir()) == ["hil_report.json"]


def test_a_killed_holder_leaves_no_claim(tmp_path):
    folder = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\n"
         "from cosim.report.run_folder import RunFolder\n"
         f"RunFolder({str(folder)!r}).claim()\n"
         "print('held', flush=True)\n"
         "time.sleep(600)\n"],
        stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parents[1])
    try:
        assert holder.stdout.readline().strip() == "held"
        assert f"pid {holder.pid}" in (folder / LOCK_FILE).read_text()
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        holder.stdout.close()
    with RunFolder(folder):
        assert f"pid {os.getpid()}" in (folder / LOCK_FILE).read_text()


def test_a_run_refused_before_it_wrote_leaves_no_folder_it_made(tmp_path):
    made = tmp_path / "out" / "case"
    with pytest.raises(ValueError):
        with RunFolder(made).claim():
            raise ValueError("refused at the start")
    assert list(tmp_path.iterdir()) == []
    kept = tmp_path / "kept" / "case"  # a run that wrote keeps its folder
    with pytest.raises(ValueError):
        with RunFolder(kept).claim():
            (kept / "results.csv").write_text("# status: incomplete\n")
            raise ValueError("failed later")
    assert (kept / "results.csv").is_file()
    there = tmp_path / "there"  # a folder that was there before stays, with its lock file
    there.mkdir()
    with pytest.raises(ValueError):
        with RunFolder(there).claim():
            raise ValueError("refused")
    assert [p.name for p in there.iterdir()] == [LOCK_FILE]
