"""The native (C) step loop: the same results as the Python loop, bit for bit, through the
real FMUs; its faults, its fallback without a compiler, and its cache."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.master.native import build as native_build
from cosim.master.observers import Progress
from cosim.master.runner import run_scenario
from cosim.scenarios.scenario import load_scenario

from fmu_helpers import build_stub_controller

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def disturbed():
    # Noise on both inputs, 2 s: every signal column and both FMUs' paths are exercised.
    return load_scenario("disturbed").with_changes(duration=2.0)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_native_loop_is_bit_identical_to_python_loop(fmu_dir, disturbed, algorithm):
    runs = {loop: run_scenario(disturbed, fmu_dir=fmu_dir, progress=False, algorithm=algorithm,
                               loop=loop) for loop in ("native", "python")}
    assert runs["native"].loop == "native" and runs["python"].loop == "python"
    native, python = runs["native"].columns, runs["python"].columns
    assert list(native) == list(python)
    assert len(native["time"]) == disturbed.steps
    for name in python:
        assert np.array_equal(native[name], python[name]), name
    assert np.ptp(native["dVp"]) > 0 and np.ptp(native["Vp"]) > 0  # a run that did something


def test_auto_takes_the_native_loop_here(fmu_dir, disturbed):
    """This machine has a C compiler: the default run is native (else the suite would never
    see the loop that users get)."""
    assert native_build.load_library() is not None, native_build.unavailable_reason()
    assert run_scenario(disturbed, fmu_dir=fmu_dir, progress=False).loop == "native"


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("loop", ["native", "python"])
def test_fault_inside_a_chunk_keeps_the_steps_before(fmu_dir, tmp_path, loop, algorithm):
    """A discard at step 62 (t = 0.124 s, inside the first chunk of 250): both loops stop
    there with the FMU's message and record exactly the 62 steps before it."""
    fmu = build_stub_controller(
        tmp_path, f"Faulty{loop.capitalize()}{algorithm[0].upper()}",
        "discards from doStep at t >= 0.123 s",
        "        if current_time >= 0.123:\n"
        "            self.log(\"fault injected by the test\", Fmi2Status.error)\n"
        "            return False", volts=1.0)
    from cosim.master.system import load_system

    spec = load_system()
    spec.replace_fmu("controller", str(fmu))
    plain = tmp_path / "plain.toml"  # no [controller] gains: the stub has none
    plain.write_text("duration = 1.0\n[reference.theta]\namplitude = 0.1\n")
    scenario = load_scenario(str(plain))
    result = run_scenario(scenario, spec, fmu_dir, progress=False, loop=loop,
                          algorithm=algorithm)
    assert result.loop == loop
    assert not result.complete
    assert "fmi2DoStep at t = 0.124 s returned discard" in result.error
    assert "fault injected by the test" in result.error
    assert len(result.columns["time"]) == 62
    assert np.all(result.columns["Vp"] == 1.0)


def test_progress_bar_counts_every_step_of_chunks():
    """Observers see the last step of each chunk: the bar still ends at the step count."""
    bar = Progress(1000, "test", enabled=True, every=250)
    for k in (249, 499, 749, 999):
        bar(k, 0.0)
    assert bar.bar.n == 1000
    bar.close()


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env={**os.environ, **env})


def test_without_a_compiler_auto_falls_back_and_native_is_a_clear_error(fmu_dir, tmp_path):
    env = {"CC": "no-such-compiler-here", "COSIM_CACHE_DIR": str(tmp_path / "empty_cache")}
    proc = _python(
        "from cosim.master.runner import run_scenario\n"
        "from cosim.scenarios.scenario import load_scenario\n"
        "s = load_scenario('undisturbed').with_changes(duration=0.1)\n"
        f"print(run_scenario(s, fmu_dir={str(fmu_dir)!r}, progress=False).loop)\n", **env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "python"
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", "--scenario", "undisturbed",
                           "--loop", "native", "--fmu-dir", str(fmu_dir), "--out",
                           str(tmp_path / "out"), "--no-plots", "--no-progress"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, **env})
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert "--loop native" in lines[0] and "--loop python" in lines[0]
    assert "$CC names 'no-such-compiler-here', which is not on the PATH" in lines[0]


def test_no_compiler_on_the_path_is_said(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env.update(PATH=str(empty), COSIM_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", "from cosim.master.native import build as native_build\n"
                           "print(native_build.load_library(), native_build.unavailable_reason())"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert proc.stdout.startswith("None no C compiler found"), proc.stdout + proc.stderr


def test_compiled_once_then_loaded_from_the_cache(tmp_path):
    """The first process compiles into the cache; the next one finds it there (and needs no
    compiler)."""
    code = ("from cosim.master.native import build as native_build\n"
            "print(native_build.load_library() is not None, native_build.unavailable_reason())\n")
    cache = tmp_path / "cache"
    first = _python(code, COSIM_CACHE_DIR=str(cache))
    assert first.stdout.split()[0] == "True", first.stdout + first.stderr
    built = list(cache.glob("step_loop-*.so"))
    assert len(built) == 1
    stamp = built[0].stat().st_mtime_ns
    second = _python(code, COSIM_CACHE_DIR=str(cache), CC="no-such-compiler-here")
    assert second.stdout.split()[0] == "True", second.stdout + second.stderr
    assert built[0].stat().st_mtime_ns == stamp


def test_a_compile_error_is_reported_not_raised(tmp_path, monkeypatch):
    """A compiler that fails (here: one that rejects every file) leaves the loop unavailable
    with the reason, and nothing half-written in the cache."""
    failing = tmp_path / "failing-cc"
    failing.write_text("#!/bin/sh\necho 'step_loop.c:1: error: injected by the test' >&2\nexit 1\n")
    failing.chmod(0o755)
    monkeypatch.setenv("CC", str(failing))
    monkeypatch.setenv("COSIM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(native_build, "_library", None)
    monkeypatch.setattr(native_build, "_unavailable", None)
    assert native_build.load_library() is None
    assert "injected by the test" in native_build.unavailable_reason()
    assert not list((tmp_path / "cache").glob("*.so"))


@pytest.mark.parametrize("script, args, expected", [
    ("pythonfmu_floor.py", ["--steps", "500", "--repeat", "1"],
     ("native loop:", "python loop:", "direct in-process", "times the direct simulation")),
    ("instance_leak.py", ["--cycles", "3"], ("KB per cycle", "classes alive", "sys.path entries")),
    ("cosim_speed.py", ["--repeat", "1"],
     ("3 FMUs (estimator), native", "2 FMUs (no estimator), native", "direct in-process")),
    ("passivity_term.py", [], ("passivity: complete", "|1/2 M'_yy s_psi|: max", "gamma_psi")),
])
def test_speed_benchmarks_run(script, args, expected):
    """The speed scripts run and print their figures (which no test checks: they are the
    benchmark's)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], env=env,
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode == 0, f"exit {run.returncode}\n{run.stdout}\n{run.stderr[-3000:]}"
    for text in expected:
        assert text in run.stdout, (text, run.stdout)


@pytest.mark.parametrize("unsafe", ["folder writable by others", "library writable by others"])
def test_a_library_others_could_have_replaced_is_not_loaded(tmp_path, monkeypatch, unsafe):
    """The cache's library is loaded only if this user owns it and no one else can write
    it or its folder: a planted one is refused, and the loop says why."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("COSIM_CACHE_DIR", str(cache))
    monkeypatch.setattr(native_build, "_library", None)
    monkeypatch.setattr(native_build, "_unavailable", None)
    assert native_build.load_library() is not None  # compiled into a private folder
    (library,) = cache.glob("step_loop-*.so")
    if unsafe.startswith("folder"):
        cache.chmod(0o777)
    else:
        library.chmod(0o666)
    monkeypatch.setattr(native_build, "_library", None)
    monkeypatch.setattr(native_build, "_unavailable", None)
    assert native_build.load_library() is None
    assert "writable by others" in native_build.unavailable_reason()


def test_auto_says_why_it_ran_the_python_loop(fmu_dir, tmp_path, monkeypatch, capsys):
    """--loop auto where the native loop cannot be had (here: a planted library writable by
    others in the cache): the run completes on the Python loop and says why, on stderr and
    in metrics.json's notes; --loop python says nothing."""
    import json

    from cosim.cli import main

    monkeypatch.setattr(native_build, "_library", None)
    monkeypatch.setattr(native_build, "_unavailable", "library writable by others: not loaded")
    scenario = tmp_path / "short.toml"
    text = (Path(__file__).parents[1] / "cosim" / "scenarios" / "verify_undisturbed.toml").read_text()
    scenario.write_text(text.replace("duration = 30.0", "duration = 0.5"))
    for loop, expect_note in (("auto", True), ("python", False)):
        out = tmp_path / loop
        assert main(["run", "--scenario", str(scenario), "--fmu-dir", str(fmu_dir), "--out",
                     str(out), "--no-progress", "--no-plots", "--loop", loop]) == 0
        err = capsys.readouterr().err
        notes = json.loads((out / "verify_undisturbed" / "metrics.json").read_text())["notes"]
        said = "writable by others" in err and any("writable by others" in n for n in notes)
        assert said == expect_note, (loop, err, notes)
