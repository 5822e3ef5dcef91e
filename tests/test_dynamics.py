"""Equations of motion (paper eqs. 1-7, general form) against hand-computed values, and the
equilibria they imply for the shipped sets."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_src.control import IPBSMCGains
from fmu_src.dynamics import Aero2Dynamics, saturate
from fmu_src.plant import Aero2Plant, initial_state
from fmu_src.reference import Sinusoid
from fmu_src.simulation import ClosedLoopCase, simulate_closed_loop

# sin(0.3) and cos(0.3), 15 digits.
SIN_03 = 0.295520206661340
COS_03 = 0.955336489125606


def test_trig_literals():
    """The literal sin/cos used by the hand computations below are right."""
    assert SIN_03 == pytest.approx(math.sin(0.3), abs=1e-14)
    assert COS_03 == pytest.approx(math.cos(0.3), abs=1e-14)


def test_paper_accelerations_by_hand(paper):
    """Paper set at theta = 0.3, theta' = 0.1, psi' = 0.2 under tau = (8.0, 0.05) N*m.

    By hand, from eqs. 1-7 (Table 1):
      c      = m_h l_cm^2 = 4.7 * 0.1674^2                 = 0.131706972
      M11    = Jp + c = 0.0232 + 0.131706972               = 0.154906972
      M22    = Jy + c cos^2 = 0.0238 + c * 0.912667801...  = 0.144004713361756
      G1     = m_h g l_cm cos = 4.7 * 9.81 * 0.1674 * cos  = 7.373584896988737
      C12    = c sin cos psi'           = 0.007436735043345   (eq. 4, row 1)
      C21    = -2 c sin cos psi'        = -0.014873470086690  (eq. 4, row 2)
      (C q')  = (C12 psi', C21 theta')  = (0.001487347008669, -0.001487347008669)
      theta'' = (8.0 - 0.001487347008669 - 0.0020*0.1 - 7.373584896988737) / M11
              = 0.624727755...  / 0.154906972                 = 4.03292213343757
      psi''   = (0.05 + 0.001487347008669 - 0.0019*0.2) / M22
              = 0.051107347... / 0.144004713361756             = 0.354900515514945
    """
    c = 4.7 * 0.1674**2
    assert c == pytest.approx(0.131706972, rel=1e-12)
    m11 = 0.0232 + c
    m22 = 0.0238 + c * COS_03**2
    assert m22 == pytest.approx(0.144004713361756, rel=1e-12)
    g1 = 4.7 * 9.81 * 0.1674 * COS_03
    assert g1 == pytest.approx(7.373584896988737, rel=1e-12)
    c12 = c * SIN_03 * COS_03 * 0.2
    c21 = -2.0 * c * SIN_03 * COS_03 * 0.2
    assert (c12, c21) == (pytest.approx(0.007436735043345, rel=1e-11),
                          pytest.approx(-0.014873470086690, rel=1e-11))
    theta_ddot = (8.0 - c12 * 0.2 - 0.0020 * 0.1 - g1) / m11
    psi_ddot = (0.05 - c21 * 0.1 - 0.0019 * 0.2) / m22
    assert theta_ddot == pytest.approx(4.03292213343757, rel=1e-12)
    assert psi_ddot == pytest.approx(0.354900515514945, rel=1e-12)

    got = Aero2Dynamics(paper).accelerations(0.3, 0.1, 0.2, 8.0, 0.05)
    assert got[0] == pytest.approx(4.03292213343757, rel=1e-12)
    assert got[1] == pytest.approx(0.354900515514945, rel=1e-12)


def test_paper_derivatives_use_lambda_as_torque(paper):
    """Eq. 7 with D_t = 1: tau = Lambda u. u = (1000, 500) V gives tau_p = 3.2 + 0.7 =
    3.9 N*m and tau_y = -3.2 + 3.05 = -0.15 N*m; the state derivative is (theta', psi',
    theta'', psi'', 0, 0) and theta'' follows from the same terms as above."""
    d = Aero2Dynamics(paper)
    assert d.torques(1000.0, 500.0) == (pytest.approx(3.9, rel=1e-12), pytest.approx(-0.15, rel=1e-12))
    c = 4.7 * 0.1674**2
    theta_ddot = (3.9 - c * SIN_03 * COS_03 * 0.2**2 - 0.0020 * 0.1 - 4.7 * 9.81 * 0.1674 * COS_03) / (0.0232 + c)
    psi_ddot = (-0.15 + 2.0 * c * SIN_03 * COS_03 * 0.2 * 0.1 - 0.0019 * 0.2) / (0.0238 + c * COS_03**2)
    # (3.9 - 0.001487347 - 0.0002 - 7.373584897) / 0.154906972 = -3.475272244 / 0.154906972
    assert theta_ddot == pytest.approx(-22.4345760499, rel=1e-10)
    # (-0.15 + 0.001487347 - 0.00038) / 0.144004713 = -0.148892653 / 0.144004713
    assert psi_ddot == pytest.approx(-1.03394291420, rel=1e-10)
    deriv = d.derivatives((0.3, 1.0, 0.1, 0.2, 0.0, 0.0), 1000.0, 500.0)
    assert deriv[0] == 0.1 and deriv[1] == 0.2
    assert deriv[2] == pytest.approx(theta_ddot, rel=1e-12)
    assert deriv[3] == pytest.approx(psi_ddot, rel=1e-12)
    assert deriv[4:] == (0.0, 0.0)


def test_aero2_accelerations_by_hand(aero2):
    """Aero2 set at theta = 0.3, theta' = 0.1, psi' = 0.2 with Vp = 5 V, Vy = -3 V.

    By hand (m_h = 0: G = K_sp sin theta; the beam and rotors turn with pitch, Jy_pitch =
    0.0219, so the yaw inertia is Jy - Jy_pitch sin^2 theta and C has k = Jy_pitch):
      tau_p   = D_t (Kpp 5 + Kpy (-3)) = 0.16743 * (0.01605 - 0.00411) = 0.0019991142
      tau_y   = D_t (Kyp 5 + Kyy (-3)) = 0.16743 * (-0.01595 - 0.0183) = -0.0057344775
      k sin cos = 0.0219 * 0.282321236698 = 0.00618283508368
      M_yy    = 0.0238 - 0.0219 * 0.0873322 = 0.0218874249833
      theta'' = (0.0019991142 - 0.00618283508*0.2^2 - 0.00199*0.1 - 0.00744*0.295520206661)
                / 0.0232                                        = -0.0278392043494565
      psi''   = (-0.0057344775 + 2*0.00618283508*0.2*0.1 - 0.00192*0.2) / 0.0218874249833
                                                                = -0.268243710767398
    """
    tau_p = 0.16743 * (0.00321 * 5 + 0.00137 * -3)
    tau_y = 0.16743 * (-0.00319 * 5 + 0.00610 * -3)
    assert tau_p == pytest.approx(0.0019991142, rel=1e-12)
    assert tau_y == pytest.approx(-0.0057344775, rel=1e-12)
    k_sc = 0.0219 * SIN_03 * math.cos(0.3)
    yaw_inertia = 0.0238 - 0.0219 * SIN_03**2
    theta_ddot = (tau_p - k_sc * 0.2**2 - 0.00199 * 0.1 - 0.00744 * SIN_03) / 0.0232
    psi_ddot = (tau_y + 2 * k_sc * 0.2 * 0.1 - 0.00192 * 0.2) / yaw_inertia
    assert theta_ddot == pytest.approx(-0.0278392043494565, rel=1e-11)
    assert psi_ddot == pytest.approx(-0.268243710767398, rel=1e-12)

    d = Aero2Dynamics(aero2)
    assert d.torques(5.0, -3.0) == (pytest.approx(tau_p, rel=1e-12), pytest.approx(tau_y, rel=1e-12))
    deriv = d.derivatives((0.3, 0.0, 0.1, 0.2, 0.0, 0.0), 5.0, -3.0)
    assert deriv[2] == pytest.approx(-0.0278392043494565, rel=1e-11)
    assert deriv[3] == pytest.approx(-0.268243710767398, rel=1e-12)
    assert d.inertia(0.3) == (0.0232, pytest.approx(0.0218874249833, rel=1e-11))
    assert d.inertia(0.0) == (0.0232, pytest.approx(0.0238, rel=1e-15))  # level flight: Jy
    # Without rotor lag the rotor voltages are the inputs: no w dynamics.
    assert deriv[4:] == (0.0, 0.0)


def test_hifi_rotor_lag_and_friction_by_hand(aero2_hifi):
    """Aero2_hifi at theta = 0.3, theta' = 0.1, psi' = 0.005, rotors at w = (2, 1) V,
    inputs u = (5, -3) V, with the pitch-dependent yaw inertia off (Jy_pitch = 0: the
    aero2 test above has it) so that lag and friction show alone.

    By hand:
      w_p', w_y' = (5 - 2)/0.165, (-3 - 1)/0.165           = 18.1818..., -24.2424...
      tau_p   = 0.16743 (0.00321*2 + 0.00137*1)            = 0.0013042797
      tau_y   = 0.16743 (-0.00319*2 + 0.00610*1)           = -0.0000468804
      f_c     = 0.0029 tanh(0.005/0.01) = 0.0029 * 0.46211715726 = 0.00134013975605
      theta'' = (0.0013042797 - 0.000199 - 0.00744*0.295520206661) / 0.0232
                                                           = -0.0471289067913951
      psi''   = (-0.0000468804 - 0.00192*0.005 - 0.00134013975605) / 0.0238
                                                           = -0.0586815191619340
    """
    friction = 0.0029 * 0.46211715726001
    assert friction == pytest.approx(0.0029 * math.tanh(0.5), rel=1e-13)
    theta_ddot = (0.16743 * (0.00321 * 2 + 0.00137) - 0.00199 * 0.1 - 0.00744 * SIN_03) / 0.0232
    psi_ddot = (0.16743 * (-0.00319 * 2 + 0.00610) - 0.00192 * 0.005 - friction) / 0.0238
    assert theta_ddot == pytest.approx(-0.0471289067913951, rel=1e-11)
    assert psi_ddot == pytest.approx(-0.0586815191619340, rel=1e-11)

    level = aero2_hifi.with_values(Jy_pitch=0.0)
    deriv = Aero2Dynamics(level).derivatives((0.3, 0.0, 0.1, 0.005, 2.0, 1.0), 5.0, -3.0)
    assert deriv[0] == 0.1 and deriv[1] == 0.005
    assert deriv[2] == pytest.approx(-0.0471289067913951, rel=1e-11)
    assert deriv[3] == pytest.approx(-0.0586815191619340, rel=1e-11)
    assert deriv[4] == pytest.approx(3.0 / 0.165, rel=1e-13)
    assert deriv[5] == pytest.approx(-4.0 / 0.165, rel=1e-13)


def test_saturation_and_disturbance_order(aero2):
    """The limit applies to the command, the disturbance is added after it (eq. 7 with d)."""
    plant = Aero2Plant(aero2)
    assert plant.rotor_inputs(30.0, -30.0, 1.5, -0.5) == (25.5, -24.5)
    assert plant.rotor_inputs(3.0, -2.0, 0.0, 0.0) == (3.0, -2.0)
    assert saturate(math.inf, 24.0) == 24.0 and saturate(-1e9, math.inf) == -1e9



def test_aero2_equilibrium_under_constant_voltages(aero2):
    """Held at Vp = 1 V, Vy = 0.5 V from rest, the Aero 2 settles at K_sp sin(theta) =
    D_t (Kpp Vp + Kpy Vy), yaw rate D_t (Kyp Vp + Kyy Vy)/D_y (with Jy_pitch = 0: the
    centrifugal torque of the steady yaw rate on a pitch-dependent yaw inertia is left out).

    By hand: tau_p = 0.16743*(0.00321 + 0.000685) = 6.5213985e-4 N*m,
    small angle 6.5213985e-4/0.00744 = 0.0876532 rad, asin form 0.0877656 rad;
    psi' = 0.16743*(-0.00319 + 0.00305)/0.00192 = -0.01220844 rad/s.
    """
    small_angle = 0.16743 * (0.00321 * 1.0 + 0.00137 * 0.5) / 0.00744
    assert small_angle == pytest.approx(0.0876532, rel=1e-6)
    exact = math.asin(small_angle)
    yaw_rate = 0.16743 * (-0.00319 * 1.0 + 0.00610 * 0.5) / 0.00192
    # Pitch decays at D_p/(2 J_p) = 0.043 1/s: 600 s leave e^-25.7 of the transient.
    plant = Aero2Plant(aero2.with_values(Jy_pitch=0.0), max_substep=0.05)
    state = initial_state()
    for _ in range(12000):
        state = plant.step(state, 1.0, 0.5, 0.0, 0.0, 0.05)
    assert state[0] == pytest.approx(exact, abs=1e-8)
    assert state[2] == pytest.approx(0.0, abs=1e-8)
    assert state[3] == pytest.approx(yaw_rate, rel=1e-8)
    assert state[0] == pytest.approx(small_angle, rel=2e-3)  # small-angle form: 0.13 % off
    assert abs(state[0] - small_angle) > 1e-4                # ... and the sin is really there
    assert plant.equilibrium_pitch(1.0, 0.5) == pytest.approx(exact, rel=1e-12)


def test_equilibrium_pitch_limits(aero2, paper):
    """No equilibrium beyond K_sp, and none defined with the paper's gravity term or a
    pitch-dependent yaw inertia."""
    with pytest.raises(ValueError, match="Jy_pitch = 0 "):
        Aero2Plant(aero2).equilibrium_pitch(1.0, 0.0)
    plant = Aero2Plant(aero2.with_values(Jy_pitch=0.0))
    # 0.16743*(0.00321 + 0.00137)*24 = 0.0184 N*m > K_sp = 0.00744 N*m: sin(theta) > 1.
    with pytest.raises(ValueError, match="no pitch equilibrium"):
        plant.equilibrium_pitch(24.0, 24.0)
    # Beyond the limit the command saturates: 100 V gives the same angle as 24 V would.
    assert plant.equilibrium_pitch(100.0, -100.0) == plant.equilibrium_pitch(24.0, -24.0)
    with pytest.raises(ValueError):
        Aero2Plant(paper).equilibrium_pitch(1.0, 0.0)


def test_paper_set_needs_about_2000_volts(paper):
    """Holding theta = 0 with Table 1 needs Lambda u = (m_h g l_cm, 0).

    By hand (Cramer): m_h g l_cm = 4.7*9.81*0.1674 = 7.7183118 N*m,
    det = 0.0032*0.0061 - 0.0014*(-0.0032) = 2.4e-5,
    Vp = 0.0061*7.7183118/2.4e-5 = 1961.74 V, Vy = 0.0032*7.7183118/2.4e-5 = 1029.11 V.
    """
    gravity = 4.7 * 9.81 * 0.1674
    det = 0.0032 * 0.0061 - 0.0014 * (-0.0032)
    vp, vy = 0.0061 * gravity / det, 0.0032 * gravity / det
    assert vp == pytest.approx(1961.7375825, rel=1e-9)
    assert vy == pytest.approx(1029.10824, rel=1e-9)
    assert 1900.0 < vp < 2100.0
    # Those voltages hold the paper's helicopter still at theta = 0 ...
    acc = Aero2Dynamics(paper).accelerations(0.0, 0.0, 0.0, *Aero2Dynamics(paper).torques(vp, vy))
    assert acc == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12))
    # ... and the law, unlimited, settles on them when regulating to 0.
    run = simulate_closed_loop(ClosedLoopCase(plant=paper, duration=1.0, step=0.002))
    assert np.abs(run["theta"]).max() < 1e-9
    assert run["Vp"][-1] == pytest.approx(vp, rel=1e-6)
    assert run["Vy"][-1] == pytest.approx(vy, rel=1e-6)


def test_paper_set_falls_with_24_volt_limit(paper):
    """With the Aero 2's +-24 V, Table 1's helicopter cannot hold itself (0.11 N*m of thrust
    against 7.7 N*m of gravity): it falls from theta = 0 onto its end-stop at -pi/2 (within
    0.3 s; seen: 0.266 s) and stays by it, nose down, its thrust against a gravity torque
    that vanishes there (without the stops it fell past -pi/2 towards -pi, through the
    table)."""
    limited = paper.with_values(V_max=24.0)
    case = ClosedLoopCase(plant=limited, gains=IPBSMCGains(), duration=2.0, step=0.002,
                          reference_theta=Sinusoid(), reference_psi=Sinusoid())
    run = simulate_closed_loop(case)
    theta = run["theta"]
    assert np.all(np.abs(run["Vp"]) <= 24.0) and run["Vp"][0] == 24.0  # pushes up, saturated
    assert theta.min() == -math.pi / 2             # on the stop, not past it
    assert np.all(theta <= 1e-12)                  # never rose above the start
    landed = int(np.argmax(theta == -math.pi / 2))
    assert landed * 0.002 < 0.3 and np.all(theta[landed:] < -math.pi / 2 + 0.05)


@pytest.mark.parametrize("set_name", ["aero2", "paper"])
def test_energy_and_yaw_momentum_are_conserved_without_damping_or_input(set_name, request):
    """No damping, friction or input, fast pitch motion while yawing (M' large): the energy
    1/2 M_pp theta'^2 + 1/2 M_yy(theta) psi'^2 + U(theta) and the yaw momentum M_yy psi'
    (psi is cyclic) stay what they were, to RK4's accuracy at 1 ms, over 10 s. U is written
    here: K_sp (1 - cos theta) + m_h g l_cm sin theta; M_yy = Jy + c cos^2 - Jy_pitch sin^2.
    Without end-stops (theta_stop = inf): Table 1's beam swings over the top here."""
    p = request.getfixturevalue(set_name).with_values(Dp=0.0, Dy=0.0, Fc_yaw=0.0, tau_rotor=0.0,
                                                       theta_stop=math.inf)
    if set_name == "aero2":
        assert p.Jy_pitch > 0  # the Aero 2's M' comes from Jy_pitch alone (m_h = 0)
    c = p.m_h * p.l_cm**2

    def yaw_inertia(theta):
        return p.Jy + c * math.cos(theta) ** 2 - p.Jy_pitch * math.sin(theta) ** 2

    def energy(x):
        theta, _, theta_dot, psi_dot = x[:4]
        return (0.5 * (p.Jp + c) * theta_dot**2 + 0.5 * yaw_inertia(theta) * psi_dot**2
                + p.K_sp * (1.0 - math.cos(theta)) + p.m_h * p.g * p.l_cm * math.sin(theta))

    plant = Aero2Plant(p, max_substep=0.001)
    state = (0.6, 0.0, 2.0, 3.0, 0.0, 0.0)
    e0, momentum0 = energy(state), yaw_inertia(state[0]) * state[3]
    pitch_seen = []
    for _ in range(1000):
        state = plant.step(state, 0.0, 0.0, 0.0, 0.0, 0.01)
        pitch_seen.append(state[0])
    assert max(pitch_seen) - min(pitch_seen) > 0.5  # the pitch really moved
    assert energy(state) == pytest.approx(e0, rel=1e-8)
    assert yaw_inertia(state[0]) * state[3] == pytest.approx(momentum0, rel=1e-8)
