"""FMI 2.0's call sequence, in-process (the slave class called directly): a call made in a
mode where the standard does not allow it is reported as an error naming the call and the
mode, and the instance then refuses to step, instead of the call being taken silently."""
from __future__ import annotations

import pytest
from pythonfmu.enums import Fmi2Status

from controller_fmu.ipbsmc_slave import IPBSMC
from plant_fmu.aero2plant_slave import Aero2Plant


def errors(slave) -> list[str]:
    return [m.msg for m in slave.log_queue if m.status in (Fmi2Status.error, Fmi2Status.fatal)]


def in_step_mode(cls):
    slave = cls(instance_name="x")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert errors(slave) == []
    return slave


@pytest.mark.parametrize("cls", [Aero2Plant, IPBSMC])
@pytest.mark.parametrize("call, named", [
    (lambda s: s.exit_initialization_mode(), "exitInitializationMode called in step mode"),
    (lambda s: s.enter_initialization_mode(), "enterInitializationMode called in step mode"),
    (lambda s: s.setup_experiment(0.0), "setupExperiment called in step mode"),
])
def test_a_call_out_of_sequence_is_an_error(cls, call, named):
    slave = in_step_mode(cls)
    call(slave)
    assert any(named in m for m in errors(slave)), errors(slave)
    assert slave.do_step(0.0, 0.002) is False  # the fault stays: the instance cannot go on


def test_exit_before_enter_is_an_error():
    slave = IPBSMC(instance_name="x")
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    assert any("exitInitializationMode called in instantiated mode" in m for m in errors(slave))


def test_the_standard_sequence_steps():
    slave = in_step_mode(Aero2Plant)
    assert slave.do_step(0.0, 0.002) is True
