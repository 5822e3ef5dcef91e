"""The two FMUs co-simulated by libcosim (Open Simulation Platform) through libcosimpy.

libcosim's fixed-step algorithm steps all slaves from the values present at t_k and
transfers outputs to inputs after the step (Jacobi): the plant holds, over [t_k, t_k + h],
the voltages the controller computed at t_{k-1} (at k = 0 those of its initialisation,
which equal the law at t_0: libcosim reads the plant's outputs in initialisation mode and
passes them to the controller before it leaves initialisation, so the plant must answer
its initial state there, not its start values). The same scheme through FMPy (:class:`fmu_helpers.ClosedLoop`
with ``scheme="jacobi"``) and as a direct simulation with a one-step delay must therefore
agree with libcosim to round-off.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from fmu_src.control import IPBSMCGains  # noqa: E402
from fmu_src.reference import Sinusoid  # noqa: E402
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop  # noqa: E402

from fmu_helpers import (CONTROLLER_OUTPUTS, PLANT_OUTPUTS, free_loop, jacobi_direct, make_loop,  # noqa: E402
                         max_abs_diff)

REF_THETA = Sinusoid(amplitude=0.3, frequency=0.05)
REF_PSI = Sinusoid(amplitude=1.0, frequency=0.05)
X0 = (0.1, -0.2, 0.0, 0.0)
DURATION = 4.0

# libcosim counts time in integer nanoseconds: its t_k is k*h rounded through int64 ns and
# converted back, which can differ from the float k*h by an ulp. Through the internal
# reference that ulp reaches the law, whose voltage gain on a pitch error is
# (Jp*lambda_i)/(D_t*Kpp) ~ 1e2 V/rad: ~1e-13 V, observed 5e-13 V. Tolerances with margin:
ANGLE_ATOL = 1e-11   # rad, rad/s
VOLTAGE_ATOL = 1e-9  # V, and the controller's other outputs

_KEEP_ALIVE = []
"""libcosim executions are kept until the process ends: unloading a pythonfmu library
while other pythonfmu instances live is unsafe (fmi-toolchain notes)."""


def _libcosim_run(plant_fmu, controller_fmu, params, h, steps, gains):
    """Closed loop in libcosim; row k = plant outputs at t_k and controller outputs of its
    step at t_k (so rows line up with :class:`fmu_helpers.ClosedLoop`'s)."""
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(int(round(h * 1e9)))
    plant = ex.add_local_slave(CosimLocalSlave(str(plant_fmu.path), "plant"))
    ctrl = ex.add_local_slave(CosimLocalSlave(str(controller_fmu.path), "controller"))
    assert plant >= 0 and ctrl >= 0
    p, c = plant_fmu.vr, controller_fmu.vr
    for name, value in params.as_dict().items():
        if plant_fmu.variables[name].type == "Integer":
            assert ex.integer_initial_value(plant, p(name), int(value))
            assert ex.integer_initial_value(ctrl, c(name), int(value))
        else:
            assert ex.real_initial_value(plant, p(name), float(value))
            assert ex.real_initial_value(ctrl, c(name), float(value))
    for name, value in zip(("theta_0", "psi_0", "theta_dot_0", "psi_dot_0"), X0):
        assert ex.real_initial_value(plant, p(name), value)
    for name in ("lambda_theta", "lambda_psi", "lambda_i_theta", "lambda_i_psi",
                 "gamma_theta", "gamma_psi", "phi"):
        assert ex.real_initial_value(ctrl, c(name), float(getattr(gains, name)))
    assert ex.boolean_initial_value(ctrl, c("use_sign"), gains.use_sign)
    assert ex.boolean_initial_value(ctrl, c("internal_reference"), True)
    for axis, ref in (("theta", REF_THETA), ("psi", REF_PSI)):
        for field in ("amplitude", "frequency", "phase", "offset"):
            assert ex.real_initial_value(ctrl, c(f"{axis}_ref_{field}"), float(getattr(ref, field)))
    for name in PLANT_OUTPUTS:
        ex.connect_real_variables(plant, p(name), ctrl, c(name))
    for name in ("Vp", "Vy"):
        ex.connect_real_variables(ctrl, c(name), plant, p(name))
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    _KEEP_ALIVE.append((ex, observer))

    plant_vrs = [p(n) for n in PLANT_OUTPUTS]
    ctrl_vrs = [c(n) for n in CONTROLLER_OUTPUTS]
    rows = []
    y = list(X0)  # plant outputs at t_0 (no quantization in the sets used here)
    for _ in range(steps):
        assert ex.step(), "libcosim step failed"
        u = observer.last_real_values(ctrl, ctrl_vrs)
        rows.append((*y, *u))
        y = observer.last_real_values(plant, plant_vrs)
    rows = np.asarray(rows)
    names = (*PLANT_OUTPUTS, *CONTROLLER_OUTPUTS)
    return {name: rows[:, i] for i, name in enumerate(names)}


def _compare(a, b):
    for name in PLANT_OUTPUTS:
        assert max_abs_diff(a[name], b[name]) <= ANGLE_ATOL, (name, max_abs_diff(a[name], b[name]))
    for name in CONTROLLER_OUTPUTS:
        assert max_abs_diff(a[name], b[name]) <= VOLTAGE_ATOL, (name, max_abs_diff(a[name], b[name]))


@pytest.fixture(scope="module")
def libcosim_2ms(plant_fmu, controller_fmu, aero2):
    """The aero2 closed loop in libcosim, 2 ms, 4 s, internal references."""
    return _libcosim_run(plant_fmu, controller_fmu, aero2, 0.002, int(DURATION / 0.002), IPBSMCGains())


def test_libcosim_matches_jacobi_fmpy(libcosim_2ms, plant_fmu, controller_fmu, aero2):
    """libcosim and the FMPy Jacobi master agree to round-off (tolerances above)."""
    steps = len(libcosim_2ms["theta"])
    loop = make_loop(plant_fmu, controller_fmu, aero2, 0.002, x0=X0, scheme="jacobi",
                     reference_theta=REF_THETA, reference_psi=REF_PSI, internal_reference=True,
                     name="_jacobi")
    run = loop.run(steps)
    free_loop(loop)
    _compare(libcosim_2ms, run)
    assert np.abs(libcosim_2ms["Vp"]).max() > 1.0


def test_libcosim_matches_delayed_direct_simulation(libcosim_2ms, aero2):
    """libcosim equals the direct simulation with a one-step delay on the voltages."""
    steps = len(libcosim_2ms["theta"])
    _compare(libcosim_2ms, jacobi_direct(aero2, aero2, IPBSMCGains(), REF_THETA, REF_PSI, 0.002,
                                         steps, X0))


def _gs_difference(lc, params, h):
    steps = len(lc["theta"])
    direct = simulate_closed_loop(ClosedLoopCase(
        plant=params, gains=IPBSMCGains(), reference_theta=REF_THETA, reference_psi=REF_PSI,
        duration=steps * h, step=h, x0=X0))
    return max(max_abs_diff(lc["theta"], direct["theta"]), max_abs_diff(lc["psi"], direct["psi"]))


def test_libcosim_close_to_gauss_seidel(libcosim_2ms, plant_fmu, controller_fmu, aero2):
    """libcosim (Jacobi) against the direct Gauss-Seidel simulation: they differ only by the
    one-step delay on the voltages, an O(h) perturbation of the loop. So the angle difference
    (i) is far below the tracking scale (bound 2e-3 rad, against references of 0.3 and 1 rad),
    (ii) is not round-off (the delay is real) and (iii) halves when h is halved (1 ms run)."""
    d2 = _gs_difference(libcosim_2ms, aero2, 0.002)
    lc_1ms = _libcosim_run(plant_fmu, controller_fmu, aero2, 0.001, int(DURATION / 0.001), IPBSMCGains())
    d1 = _gs_difference(lc_1ms, aero2, 0.001)
    print(f"libcosim vs Gauss-Seidel: {d2:.3g} rad at 2 ms, {d1:.3g} rad at 1 ms")
    assert d2 < 2e-3, d2
    assert d2 > 1e-8
    assert 0.35 < d1 / d2 < 0.65, (d1, d2)
