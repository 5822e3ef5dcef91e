"""Ctrl-C during a run: recorded by the master, acted on between steps (never inside an
FMU), the steps so far kept."""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from cosim.exceptions import RunInterrupted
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


def test_a_second_signal_raises_at_once():
    with DeferredInterrupts() as interrupts:
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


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
