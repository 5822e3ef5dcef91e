"""The references (a sinusoid; sums of sinusoids, prefiltered steps and ramps): values by hand,
derivatives against finite differences, and the master's signal table bit for bit equal to
the scalar evaluation the controllers use."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.scenarios.scenario import SIGNALS, load_scenario
from fmu_src.reference import SETTLED, Ramp, Reference, Sinusoid, Step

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


# --- the composite reference: prefiltered steps and ramps, sums -------------------------------
# Finite differences: central, h = 1e-6 s, at times at least 2h away from every step's and
# ramp's t0 (r'' of a step jumps there by D w^2; r' of a step and r'' of a ramp are only
# continuous). Tolerance: 1e-6 of the derivative's scale (its peak: the sum of the
# components' peaks), far above the round-off (~eps |r| / h ~ 1e-10) and truncation
# (h^2 r''' / 6 ~ 1e-11) errors, far below any wrong factor in a formula.

H = 1e-6
TOL = 1e-6
W = 4.0  # rad/s, the prefilter
STEP = Reference(steps=(Step(1.5, 0.3),), prefilter_omega=W)
NEG_STEP = Reference(offset=0.1, steps=(Step(-0.5, -0.7),), prefilter_omega=W)
RAMP = Reference(ramps=(Ramp(2.0, 0.05),), prefilter_omega=W)
WAVES = Reference(offset=-0.1, sinusoids=(Sinusoid(0.1, 0.3, 0.2), Sinusoid(0.05, 1.1, -1.0)))
SUM = Reference(offset=0.2, sinusoids=(Sinusoid(0.1, 0.05, -math.pi / 2), Sinusoid(0.02, 0.7)),
                steps=(Step(1.0, 0.25), Step(3.0, -0.4), Step(3.0, 0.1)),
                ramps=(Ramp(0.5, 0.03), Ramp(6.0, -0.08)), prefilter_omega=2.5)


def _scales(ref: Reference) -> tuple[float, float]:
    """Peaks of |r'| and |r''| bounded by the sum of the components' peaks."""
    w = ref.prefilter_omega or 0.0
    rate = sum(abs(s.amplitude) * 2 * math.pi * s.frequency for s in ref.sinusoids)
    curv = sum(abs(s.amplitude) * (2 * math.pi * s.frequency) ** 2 for s in ref.sinusoids)
    rate += sum(abs(s.size) * w / math.e for s in ref.steps) + sum(abs(r.slope) for r in ref.ramps)
    curv += sum(abs(s.size) * w * w for s in ref.steps)
    curv += sum(abs(r.slope) * w / math.e for r in ref.ramps)
    return rate, curv


def _test_times(ref: Reference) -> list[float]:
    starts = [c.time for c in (*ref.steps, *ref.ramps)]
    w = ref.prefilter_omega or 1.0
    near = [t0 + d for t0 in starts for d in (-0.1, -1e-3, -1e-5, -3e-6, 3e-6, 1e-5, 1e-4, 1e-3,
                                              1e-2, 0.1, 0.5 / w, 1 / w, 2 / w, 5 / w)]
    # across the SETTLED cutoff, and a spread of times up to long after
    settle = [t0 + (SETTLED + d) / w for t0 in starts for d in (-0.01, 0.01)]
    spread = np.linspace(-2.0, 12.0 + 60.0 / w, 701).tolist()
    return [t for t in near + settle + spread if all(abs(t - t0) > 2 * H for t0 in starts)]


@pytest.mark.parametrize("ref", [STEP, NEG_STEP, RAMP, WAVES, SUM],
                         ids=["step", "negative-step", "ramp", "sinusoids", "sum"])
def test_composite_derivatives_match_finite_differences(ref):
    rate_scale, curv_scale = _scales(ref)
    times = _test_times(ref)
    assert len(times) > 700
    for t in times:
        (r_m, rd_m, _), (_, rd, rdd), (r_p, rd_p, _) = (ref.evaluate(t + d) for d in (-H, 0.0, H))
        assert abs((r_p - r_m) / (2 * H) - rd) <= TOL * rate_scale, t
        assert abs((rd_p - rd_m) / (2 * H) - rdd) <= TOL * curv_scale, t


def test_step_values_at_its_time_peaks_and_settling():
    size, t0, w = 0.3, 1.5, W
    assert STEP.evaluate(t0) == (0.0, 0.0, size * w * w)  # r'' peaks at tau = 0
    assert STEP.evaluate(t0 - 1e-9) == (0.0, -0.0, -0.0)  # nothing before t0
    r, r_dot, r_ddot = STEP.evaluate(t0 + 1 / w)  # r' peaks at tau = 1/w, where r'' = 0
    assert r_dot == pytest.approx(size * w / math.e, rel=1e-14)
    assert r_ddot == pytest.approx(0.0, abs=1e-15)
    assert r == pytest.approx(size * (1 - 2 / math.e), rel=1e-14)
    grid = sorted(np.linspace(t0 - 1.0, t0 + 30.0 / w, 20001).tolist() + [t0])
    rs, r_dots, r_ddots = STEP.evaluate_many(grid)
    assert max(r_dots) <= size * w / math.e * (1 + 1e-14)
    assert max(r_dots) == pytest.approx(size * w / math.e, rel=1e-6)
    assert max(abs(v) for v in r_ddots) == size * w * w
    assert min(rs) == 0.0 and max(rs) <= size  # no overshoot: critically damped
    for t, r, r_dot, r_ddot in zip(grid, rs, r_dots, r_ddots):
        if t >= t0 + 20 / w:  # settled: within 1e-6 of the size
            assert abs(r - size) <= 1e-6 * size and abs(r_dot) <= 1e-6 * size * w
            assert abs(r_ddot) <= 1e-6 * size * w * w
    assert STEP.evaluate(t0 + SETTLED / w + 1.0) == (size, -0.0, -0.0)
    # a negative step is the mirror image, on top of the offset
    r, r_dot, r_ddot = NEG_STEP.evaluate(-0.5 + 1 / W)
    assert r_dot == pytest.approx(-0.7 * W / math.e, rel=1e-14)
    assert NEG_STEP.evaluate(-0.5) == (0.1, 0.0 * -0.7, -0.7 * W * W)


def test_ramp_values_at_its_time_peaks_and_lag():
    slope, t0, w = 0.05, 2.0, W
    assert RAMP.evaluate(t0) == (0.0, 0.0, 0.0)  # r, r', r'' all continuous at t0
    r, r_dot, r_ddot = RAMP.evaluate(t0 + 1 / w)  # r'' peaks at tau = 1/w
    assert r_ddot == pytest.approx(slope * w / math.e, rel=1e-14)
    assert r_dot == pytest.approx(slope * (1 - 2 / math.e), rel=1e-14)
    assert r == pytest.approx(slope * (1 / w - (2 - 3 / math.e) / w), rel=1e-12)
    grid = np.linspace(t0 - 1.0, t0 + 30.0 / w, 20001).tolist()
    _, r_dots, r_ddots = RAMP.evaluate_many(grid)
    assert max(r_ddots) <= slope * w / math.e * (1 + 1e-14)
    assert min(r_dots) == 0.0 and max(r_dots) <= slope
    tau = 20 / w  # settled: the rate is the slope, the ramp lags 2/w behind k tau
    r, r_dot, r_ddot = RAMP.evaluate(t0 + tau)
    assert abs(r_dot - slope) <= 1e-6 * slope and abs(r - slope * (tau - 2 / w)) <= 1e-6 * slope / w
    # r is the integral of r' (trapezoid on a fine grid), from 0 at t0
    fine = np.linspace(t0, t0 + 3.0, 300001)
    rates = np.array(RAMP.evaluate_many(fine.tolist())[1])
    integral = float(np.sum((rates[1:] + rates[:-1]) / 2 * np.diff(fine)))
    assert RAMP.evaluate(t0 + 3.0)[0] == pytest.approx(integral, rel=1e-9)


def test_one_sinusoid_reference_has_the_bits_of_the_sinusoid():
    ref = Reference(offset=WAVE.offset, sinusoids=(Sinusoid(WAVE.amplitude, WAVE.frequency, WAVE.phase),))
    times = (np.arange(3000) * 0.002).tolist()
    assert ref.evaluate_many(times) == WAVE.evaluate_many(times)
    assert [ref.evaluate(t) for t in times[::7]] == [WAVE.evaluate(t) for t in times[::7]]
    assert ref.as_sinusoid() == WAVE
    assert SUM.as_sinusoid() is None and STEP.as_sinusoid() is None and WAVES.as_sinusoid() is None


def _bits(values: list[float]) -> list[int]:
    return np.asarray(values, dtype=float).view(np.uint64).tolist()


@pytest.mark.parametrize("order", ["increasing", "shuffled"])
def test_composite_many_times_give_the_bits_of_one_time(order):
    w = SUM.prefilter_omega
    times = (np.arange(40000) * 0.002).tolist()  # 80 s: past every SETTLED cutoff
    times += [1.0, 3.0, 0.5, 6.0, 6.0 + SETTLED / w, 3.0 + SETTLED / w]  # exactly t0, the cutoff
    times.sort()
    if order == "shuffled":
        np.random.default_rng(3).shuffle(times)
    many = SUM.evaluate_many(times)
    one = [SUM.evaluate(t) for t in times]
    for column in range(3):
        assert _bits(many[column]) == _bits([row[column] for row in one])


def test_reference_construction_is_checked():
    with pytest.raises(ValueError, match="prefilter_omega"):
        Reference(steps=(Step(1.0, 0.1),))
    with pytest.raises(ValueError, match="prefilter_omega"):
        Reference(ramps=(Ramp(1.0, 0.1),))
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="prefilter_omega"):
            Reference(steps=(Step(1.0, 0.1),), prefilter_omega=bad)
    assert Reference(steps=[Step(1.0, 0.1)], prefilter_omega=1.0).steps == (Step(1.0, 0.1),)
