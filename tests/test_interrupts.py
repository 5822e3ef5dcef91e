"""Ctrl-C during a run: recorded by the master, acted on between steps (never inside an
FMU), the steps so far kept."""
from __future__ import annotations

import os
import signal
import threading

import pytest

from cosim.exceptions import RunInterrupted
from cosim.master import interrupts as interrupts_module
from cosim.master.interrupts import DeferredInterrupts
from cosim.master import runner as runner_module
from cosim.master.native.loop import CHUNK
from cosim.master.observers import Progress
from cosim.master.runner import run_scenario
from cosim.scenarios.scenario import load_scenario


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
def test_ctrl_c_mid_run_stops_between_steps_with_the_steps_so_far(fmu_dir, loop, monkeypatch):
    scenario = load_scenario("undisturbed").with_changes(duration=120.0)  # about 2 s of stepping
    stepping, done = threading.Event(), threading.Event()

    class SignalledProgress(Progress):
        """The run's progress observer, which tells the test that steps were taken (after
        the first step, or the first chunk of the native loop)."""

        def __call__(self, k: int, t: float) -> None:
            stepping.set()
            super().__call__(k, t)

    # Wait for the stepping itself, not for a time: loading and initialising the FMUs can
    # take longer than any fixed delay on a loaded machine (then the signal came before the
    # first step, and the run stopped with 0 steps).
    monkeypatch.setattr(runner_module, "Progress", SignalledProgress)

    def ctrl_c_once_the_run_steps():
        while not stepping.wait(0.01):
            if done.is_set():
                return
        os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=ctrl_c_once_the_run_steps)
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
