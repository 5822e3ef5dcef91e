"""The sinusoidal references: values by hand, derivatives against finite differences, and the
master's signal table bit for bit equal to the scalar evaluation the controllers use."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.scenarios.scenario import SIGNALS, load_scenario
from fmu_src.reference import Sinusoid

WAVE = Sinusoid(amplitude=0.3, frequency=0.05, phase=0.7, offset=-0.1)


def test_values_by_hand():
    omega = 2 * math.pi * 0.05
    r, r_dot, r_ddot = Sinusoid(0.3, 0.05, 0.0, 0.2).evaluate(0.0)
    assert (r, r_dot, r_ddot) == (0.2, pytest.approx(0.3 * omega), 0.0)
    r, r_dot, r_ddot = Sinusoid(0.3, 0.05, 0.0, 0.2).evaluate(5.0)  # a quarter period
    assert r == pytest.approx(0.5) and r_dot == pytest.approx(0.0, abs=1e-15)
    assert r_ddot == pytest.approx(-0.3 * omega**2)


def test_derivatives_match_finite_differences():
    dt = 1e-5
    for t in (0.0, 3.3, 17.9):
        r_minus, r, r_plus = (WAVE.evaluate(t + d)[0] for d in (-dt, 0.0, dt))
        assert WAVE.evaluate(t)[1] == pytest.approx((r_plus - r_minus) / (2 * dt), rel=1e-8)
        assert WAVE.evaluate(t)[2] == pytest.approx((r_plus - 2 * r + r_minus) / dt**2, rel=1e-4)


def test_many_times_give_the_bits_of_one_time():
    times = (np.arange(3000) * 0.002).tolist()
    many = WAVE.evaluate_many(times)
    assert [tuple(column[k] for column in many) for k in range(len(times))] == \
        [WAVE.evaluate(t) for t in times]


def test_scenario_signals_are_the_scalar_references():
    scenario = load_scenario("undisturbed").with_changes(duration=2.0)
    table = scenario.signals(None)
    assert table.shape == (scenario.steps, len(SIGNALS))
    for k in (0, 1, 517, scenario.steps - 1):
        theta = scenario.reference_theta.evaluate(k * scenario.step)
        psi = scenario.reference_psi.evaluate(k * scenario.step)
        assert tuple(table[k, :6]) == (theta[0], psi[0], theta[1], psi[1], theta[2], psi[2])
    assert not table[:, 6:].any()  # no disturbance asked for
