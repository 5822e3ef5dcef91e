"""The step loop's fast paths of set_real and get_real (fmu_slave/accessors.py): the second
call with the same value references takes a generated accessor, and must take exactly what
the checked path takes and give back what the instance holds."""
from __future__ import annotations

import math

import pytest

from controller_fmu.ipbsmc_slave import IPBSMC
from fmu_slave.accessors import MAX_LISTS, Accessors, fetch_function, store_function
from plant_fmu.aero2plant_slave import Aero2Plant
from test_slaves_inprocess import errors, initialized

INPUTS = ("Vp", "Vy", "dVp", "dVy")


def test_generated_accessors_store_and_fetch_by_name():
    attributes = {"a": 0.0, "b": 0.0}
    store_function(("a", "b"))(attributes, [1.5, -2.0])
    assert attributes == {"a": 1.5, "b": -2.0}
    assert fetch_function(("b", "a", "b"))(attributes) == [-2.0, 1.5, -2.0]
    store_function(())(attributes, [])  # SMC's empty controller state
    assert fetch_function(())(attributes) == []
    with pytest.raises(ValueError):
        store_function(("a", "b"))(attributes, [3.0])  # nothing stored on a short list
    assert attributes == {"a": 1.5, "b": -2.0}


def test_accessors_keep_a_bounded_number_of_lists():
    names = {vr: f"v{vr}" for vr in range(MAX_LISTS + 1)}
    accessors = Accessors(fetch_function)
    kept = [accessors.get([vr], names) for vr in range(MAX_LISTS)]
    assert all(kept) and accessors.get([0], names) is kept[0]
    assert accessors.get([MAX_LISTS], names) is None


def _plant_with_cached_inputs():
    slave, vr = initialized(Aero2Plant, "p")
    vrs = [vr[name] for name in INPUTS]
    slave.set_real(list(vrs), [1.0, 2.0, 0.0, 0.0])
    slave.set_real(list(vrs), [3.0, 4.0, 0.5, 0.25])  # the second call: the fast path
    assert slave._set_vrs == vrs  # the fast path is in use (else this test shows nothing)
    return slave, vrs


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_fast_set_refuses_a_non_finite_value_like_the_checked_path(bad):
    slave, vrs = _plant_with_cached_inputs()
    slave.set_real(list(vrs), [5.0, bad, 0.0, 0.0])
    assert (slave.Vp, slave.Vy) == (5.0, 4.0)  # the finite value is taken, the bad one not
    assert any(f"Vy = {bad!r} rejected" in m for m in errors(slave)), errors(slave)


def test_fast_set_takes_values_whose_sum_overflows():
    """1e308 + 1e308 is inf: the sum test sends the values to the checked path, which
    takes them (each is finite)."""
    slave, vrs = _plant_with_cached_inputs()
    slave.set_real(list(vrs), [1e308, 1e308, 0.0, 0.0])
    assert (slave.Vp, slave.Vy) == (1e308, 1e308) and not errors(slave)


def test_fast_set_with_a_short_value_list_stores_what_the_checked_path_does():
    slave, vrs = _plant_with_cached_inputs()
    slave.set_real(list(vrs), [7.0, 8.0])
    assert (slave.Vp, slave.Vy, slave.dVp) == (7.0, 8.0, 0.5) and not errors(slave)


def test_fast_get_reads_the_values_after_each_step():
    slave, vr = initialized(IPBSMC, "c", reals={"theta_ref": 0.1})
    outputs = [vr[name] for name in ("Vp", "Vy", "s_theta", "e_theta", "lyapunov_V")]
    seen = []
    for k in range(4):
        slave.set_real([vr["theta"], vr["theta_ref"]], [0.02 * k, 0.1])
        assert slave.do_step(k * 0.002, 0.002)
        got = slave.get_real(list(outputs))
        assert got == [slave.Vp, slave.Vy, slave.s_theta, slave.e_theta, slave.lyapunov_V]
        seen.append(got)
    assert slave._get_vrs == outputs  # served by the fast path after the first step
    assert len({tuple(v) for v in seen}) == 4  # every step's values, none held over


def test_get_in_initialisation_mode_still_sets_the_initial_outputs():
    """A list got in initialisation mode is not cached: each such call refreshes the
    InitialUnknowns from the parameters first (what libcosim reads)."""
    slave = Aero2Plant(instance_name="p")
    vr = {var.name: ref for ref, var in slave.vars.items()}
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    vrs = [vr["theta_true"], vr["psi_true"]]
    assert slave.get_real(list(vrs)) == [0.0, 0.0]
    slave.set_real([vr["theta_0"], vr["psi_0"]], [0.2, -0.1])
    assert slave.get_real(list(vrs)) == [0.2, -0.1]
    assert slave._get_vrs is None
