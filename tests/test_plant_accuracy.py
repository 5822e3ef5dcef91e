"""Accuracy of the plant FMU's integrator (:meth:`fmu_src.plant.Aero2Plant.step`, RK4 with
substeps of at most MAX_SUBSTEP) against scipy's DOP853 at 1e-12 tolerances.

The closed loop of the default scenario is run once per communication step h; its voltage
sequence is then replayed open loop through solve_ivp, one interval per communication step
with the voltage held (zero-order hold), and the angles are compared at every t_k. The
right-hand side here is written out independently of :mod:`fmu_src.dynamics`.

The Aero 2 is slow (pitch natural frequency 0.57 rad/s), so RK4 is far inside the bound:
about 1e-14 rad at MAX_SUBSTEP, and still about 1e-10 rad with 20 ms substeps. What the bound
catches is a wrong integrator or a wrong input hold (forward Euler gives 2e-4 to 1e-3 rad).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_src.control import IPBSMCController, IPBSMCGains, IPBSMCLaw
from fmu_src.plant import MAX_SUBSTEP, Aero2Plant, initial_state
from fmu_src.reference import Sinusoid
from fmu_src.sensing import Aero2Sensors
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop

REF_THETA = Sinusoid(amplitude=0.3, frequency=0.05)
REF_PSI = Sinusoid(amplitude=1.0, frequency=0.05)
DURATION = 20.0


def _rhs(params, u_p, u_y):
    """General model: M q'' + C q' + F q' + G + f_c = D_t Lambda w, w' = (u - w)/tau.

    Written here from the kinetic energy T = 1/2 M_pp theta'^2 + 1/2 M_yy(theta) psi'^2 with
    M_yy = Jy + c cos^2 theta - Jy_pitch sin^2 theta (Lagrange: the pitch equation gets
    -1/2 dM_yy/dtheta psi'^2, the yaw one d/dt(M_yy psi')), not taken from the code."""
    p = params
    c = p.m_h * p.l_cm**2

    def f(_t, x):
        theta, _psi, theta_dot, psi_dot, w_p, w_y = x
        if p.tau_rotor > 0:
            dw_p, dw_y = (u_p - w_p) / p.tau_rotor, (u_y - w_y) / p.tau_rotor
        else:
            w_p, w_y, dw_p, dw_y = u_p, u_y, 0.0, 0.0
        tau_p = p.D_t * (p.Kpp * w_p + p.Kpy * w_y)
        tau_y = p.D_t * (p.Kyp * w_p + p.Kyy * w_y)
        m_yy = p.Jy + c * math.cos(theta) ** 2 - p.Jy_pitch * math.sin(theta) ** 2
        dm_yy = -2.0 * (c + p.Jy_pitch) * math.sin(theta) * math.cos(theta)  # dM_yy/dtheta
        theta_ddot = (tau_p + 0.5 * dm_yy * psi_dot**2 - p.Dp * theta_dot
                      - p.m_h * p.g * p.l_cm * math.cos(theta) - p.K_sp * math.sin(theta)) / (p.Jp + c)
        psi_ddot = (tau_y - dm_yy * theta_dot * psi_dot - p.Dy * psi_dot
                    - p.Fc_yaw * math.tanh(psi_dot / p.omega_c_yaw)) / m_yy
        return [theta_dot, psi_dot, theta_ddot, psi_ddot, dw_p, dw_y]

    return f


def _replay(params, u, h, x0):
    """Angles (theta, psi) at t_1 .. t_n from solve_ivp with u[k] held over [t_k, t_k+1]."""
    x = np.asarray(x0, dtype=float)
    out = np.empty((len(u), 2))
    for k, (u_p, u_y) in enumerate(u):
        t0, t1 = k * h, (k + 1) * h
        sol = solve_ivp(_rhs(params, u_p, u_y), (t0, t1), x, method="DOP853",
                        rtol=1e-12, atol=1e-12, first_step=t1 - t0)
        assert sol.success, sol.message
        x = sol.y[:, -1]
        out[k] = x[:2]
    return out


def _saturated(params, vp, vy):
    lim = params.V_max
    return np.column_stack([np.clip(vp, -lim, lim), np.clip(vy, -lim, lim)])


@pytest.mark.parametrize("h", [0.001, 0.002, 0.005, 0.01, 0.02])
def test_plant_matches_solve_ivp_default_scenario(aero2, h):
    """aero2 set, default gains, theta_ref 0.3 rad and psi_ref 1.0 rad at 0.05 Hz, 20 s: the
    plant stays within 1e-6 rad of DOP853 (and within the 1e-9 rad that plant.MAX_SUBSTEP
    documents) for every communication step from 1 to 20 ms."""
    case = ClosedLoopCase(plant=aero2, gains=IPBSMCGains(), reference_theta=REF_THETA,
                          reference_psi=REF_PSI, duration=DURATION, step=h)
    run = simulate_closed_loop(case)
    n = len(run["time"])
    assert n == case.steps and run["time"][1] == h
    assert np.abs(run["Vp"]).max() > 1.0  # the loop really drives the plant
    u = _saturated(aero2, run["Vp"], run["Vy"])
    ref = _replay(aero2, u, h, (0.0,) * 6)
    # Row k of the run holds the plant at t_k; the replay gives t_1 .. t_n.
    err = max(np.abs(ref[:-1, 0] - run["theta"][1:]).max(), np.abs(ref[:-1, 1] - run["psi"][1:]).max())
    assert err < 1e-6
    assert err < 1e-9, f"plant.MAX_SUBSTEP = {MAX_SUBSTEP} documents < 1e-9 rad, got {err:.3g}"


def test_plant_matches_solve_ivp_hifi(aero2_hifi):
    """aero2_hifi (rotor lag 0.165 s, tanh-smoothed yaw friction, encoders in the loop) at
    2 ms over the default scenario: the unquantized plant state stays within 1e-6 rad of
    DOP853. The friction's tanh(psi'/0.01) is the stiffest part (Fc/omega_c/Jy = 12 1/s),
    still well inside what 2 ms RK4 resolves, so the same bound holds (measured ~1e-10 rad).
    Without the static friction: sticking is a switch of the model, not an ODE for DOP853
    (tests/test_nonidealities.py checks it against values by hand)."""
    h = 0.002
    params = aero2_hifi.with_values(Fs_yaw=0.0)
    plant, sensors = Aero2Plant(params), Aero2Sensors(params)
    ctrl = IPBSMCController(IPBSMCLaw(params, IPBSMCGains()))
    state, e_int = initial_state(), (0.0, 0.0)
    n = int(round(DURATION / h))
    u = np.empty((n, 2))
    angles = np.empty((n, 2))
    crossings = 0
    for k in range(n):
        t = k * h
        out, e_int = ctrl.step(sensors.measure(state, t), REF_THETA.evaluate(t), REF_PSI.evaluate(t), e_int, h)
        u[k] = plant.rotor_inputs(out.Vp, out.Vy, 0.0, 0.0)
        previous = state[3]
        state = plant.step(state, out.Vp, out.Vy, 0.0, 0.0, h)
        crossings += (previous > 0) != (state[3] > 0)
        angles[k] = state[:2]
    assert crossings >= 1  # the friction's sign change is part of the run
    ref = _replay(params, u, h, (0.0,) * 6)
    err = np.abs(ref - angles).max()
    print(f"hifi: max error {err:.3g} rad, {crossings} yaw-rate sign changes")
    assert err < 1e-6, f"hifi: {err:.3g} rad"
