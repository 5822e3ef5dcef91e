"""Ctrl-C during a run: recorded by the master, acted on between steps (never inside an
FMU), the steps so far kept."""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from cosim.exceptions import RunInterrupted
from cosim import interrupts as interrupts_module
from cosim.interrupts import DeferredInterrupts
from cosim.native_loop import CHUNK
from cosim.runner import run_scenario
from cosim.scenario import load_scenario


def test_a_signal_is_recorded_then_raised_by_check():
    before = signal.getsignal(signal.SIGINT)
    with DeferredInterrupts() as interrupts:
        os.kill(os.getpid(), signal.SIGINT)  # delivered before kill returns (same thread)
        assert interrupts.requested == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
    assert signal.getsignal(signal.SIGINT) is before


def test_a_quick_double_press_is_one_and_a_later_second_raises_at_once(monkeypatch):
    with DeferredInterrupts() as interrupts:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)  # within FORCE_AFTER: the same request
        assert interrupts.requested == signal.SIGINT
        monkeypatch.setattr(interrupts_module, "FORCE_AFTER", 0.0)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)


def test_check_runs_the_handler_the_signal_had_before():
    """A caller's own SIGTERM handler (one that does not raise) is what check() runs."""
    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    try:
        with DeferredInterrupts() as interrupts:
            os.kill(os.getpid(), signal.SIGTERM)
            assert seen == [] and interrupts.requested == signal.SIGTERM
            interrupts.check()
            assert seen == [signal.SIGTERM] and interrupts.requested is None
            interrupts.check()  # acted on once
            assert seen == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_an_ignored_signal_stays_ignored():
    """A study's pool worker ignores Ctrl-C: the run must not start answering it."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with DeferredInterrupts() as interrupts:
            os.kill(os.getpid(), signal.SIGINT)
            assert interrupts.requested is None
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("loop", ["native", "python"])
def test_ctrl_c_mid_run_stops_between_steps_with_the_steps_so_far(fmu_dir, loop):
    scenario = load_scenario("undisturbed").with_changes(duration=120.0)  # about 2 s of stepping
    done = threading.Event()

    def ctrl_c_once_the_run_started():
        while signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            if done.wait(0.001):
                return
        time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=ctrl_c_once_the_run_started)
    sender.start()
    try:
        with pytest.raises(RunInterrupted) as stopped:
            run_scenario(scenario, fmu_dir=fmu_dir, progress=False, loop=loop)
    finally:
        done.set()
        sender.join()
    result = stopped.value.result
    steps = len(result.columns["time"])
    assert not result.complete and result.error.startswith("interrupted by the user at t = ")
    assert 0 < steps < scenario.steps
    if loop == "native":
        assert steps % CHUNK == 0  # it stopped at the end of a chunk, in the master's code
    assert result.loop == loop


def test_run_interrupted_survives_pickling(fmu_dir):
    """It may cross a process boundary (a study worker's run): it keeps its result."""
    import pickle

    result = run_scenario(load_scenario("undisturbed").with_changes(duration=0.1),
                          fmu_dir=fmu_dir, progress=False)
    copy = pickle.loads(pickle.dumps(RunInterrupted(result)))
    assert isinstance(copy, KeyboardInterrupt)
    assert len(copy.result.columns["time"]) == len(result.columns["time"])
