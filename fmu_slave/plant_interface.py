"""The plant's FMU interface, shared by every slave that stands in for the Aero 2 (the
simulated plant and the hardware-in-the-loop slave), so that swapping them is swapping one
file: the voltages in; out, what the hardware reports (encoder angles, rate channels) and the
true state beside it (for metrics only)."""
from __future__ import annotations

from fmu_src.parameters import INTEGER_PARAMETERS, PARAMETER_RULES, PlantParameters

from .variables import Var, parameter, real_input, real_output

PLANT_INPUTS = (
    real_input("Vp", "V", "Commanded front (pitch) motor voltage, limited to +-V_max"),
    real_input("Vy", "V", "Commanded rear (yaw) motor voltage, limited to +-V_max"),
    real_input("dVp", "V", "Matched disturbance on the front motor, added after the limit"),
    real_input("dVy", "V", "Matched disturbance on the rear motor, added after the limit"),
)
PLANT_OUTPUTS = (
    real_output("theta", "rad", "Measured pitch angle: the encoder's reading"),
    real_output("psi", "rad", "Measured yaw angle: the encoder's reading"),
    real_output("theta_dot", "rad/s", "Measured pitch rate: the board's rate channel (14002)"),
    real_output("psi_dot", "rad/s", "Measured yaw rate: the board's rate channel (14003)"),
)
TRUE_STATE = (("theta_true", "rad", "pitch angle"), ("psi_true", "rad", "yaw angle"),
              ("theta_dot_true", "rad/s", "pitch rate"), ("psi_dot_true", "rad/s", "yaw rate"))


def true_outputs(source: str) -> tuple[Var, ...]:
    """The outputs of what the Aero 2 really does, for recording and metrics only (no
    shipped system wires them to a controller); ``source`` says where the values come from."""
    return tuple(real_output(name, unit, f"True {what}: {source} (for metrics, not for control)")
                 for name, unit, what in TRUE_STATE)

PARAMETER_DOC = {
    "Jp": ("kg.m2", "Pitch inertia about the pivot"),
    "Jy": ("kg.m2", "Yaw inertia about the pivot in level flight (theta = 0)"),
    "Jy_pitch": ("kg.m2", "Part of the yaw inertia that turns with the beam: yaw inertia "
                          "Jy - Jy_pitch*sin(theta)^2 (+ m_h*l_cm^2*cos(theta)^2)"),
    "Dp": ("N.m.s/rad", "Pitch viscous damping"),
    "Dy": ("N.m.s/rad", "Yaw viscous damping"),
    "Kpp": ("N/V", "Pitch thrust gain of the front rotor (Lambda[0,0])"),
    "Kpy": ("N/V", "Pitch thrust gain of the rear rotor (Lambda[0,1])"),
    "Kyp": ("N/V", "Yaw thrust gain of the front rotor (Lambda[1,0])"),
    "Kyy": ("N/V", "Yaw thrust gain of the rear rotor (Lambda[1,1])"),
    "m_h": ("kg", "Point mass of the paper's model at l_cm (0 for the Aero 2)"),
    "l_cm": ("m", "Distance of m_h from the pivot"),
    "g": ("m/s2", "Gravitational acceleration"),
    "K_sp": ("N.m/rad", "Pitch stiffness: restoring torque K_sp*sin(theta)"),
    "D_t": ("m", "Rotor arm: torque = D_t*Lambda*(sat(V)+d)"),
    "V_max": ("V", "Motor voltage limit (inf: none)"),
    "tau_rotor": ("s", "Rotor lag time constant (0: no lag)"),
    "Fc_yaw": ("N.m", "Yaw Coulomb friction (0: none)"),
    "omega_c_yaw": ("rad/s", "Rate that smooths the friction sign: tanh(psi_dot/omega_c_yaw)"),
    "counts_pitch": ("1", "Pitch encoder counts per revolution (0: exact angle)"),
    "counts_yaw": ("1", "Yaw encoder counts per revolution (0: exact angle)"),
    "rate_window": ("s", "Window of the rate channels' count difference (0: exact rate)"),
    "Fc_pitch": ("N.m", "Pitch Coulomb friction (0: none)"),
    "omega_c_pitch": ("rad/s", "Rate that smooths the pitch friction sign: "
                               "tanh(theta_dot/omega_c_pitch)"),
    "Fs_pitch": ("N.m", "Pitch static friction: torque to break away from rest (0: no sticking; "
                        "else >= Fc_pitch)"),
    "Fs_yaw": ("N.m", "Yaw static friction: torque to break away from rest (0: no sticking; "
                      "else >= Fc_yaw)"),
    "deadzone_p": ("V", "Front rotor's thrust dead zone: no thrust within +-deadzone (0: none)"),
    "deadzone_y": ("V", "Rear rotor's thrust dead zone: no thrust within +-deadzone (0: none)"),
    "reverse_thrust_p": ("1", "Front rotor's reverse thrust gain as a share of the forward one "
                              "(1: symmetric)"),
    "reverse_thrust_y": ("1", "Rear rotor's reverse thrust gain as a share of the forward one "
                              "(1: symmetric)"),
    "delay_command": ("s", "Transport delay of the motor voltages (0: none)"),
    "delay_measurement": ("s", "Transport delay of the encoder readings (0: none)"),
    "theta_rest": ("rad", "Pitch at rest without thrust: stiffness K_sp*sin(theta - theta_rest)"),
    "theta_stop": ("rad", "Pitch end-stops at +-theta_stop, met without rebound (default pi/2, "
                          "vertical; Quanser documents no range: set the unit's own; inf: "
                          "none)"),
    "theta_enc_offset": ("rad", "What the pitch encoder reads at the true zero (0: none)"),
    "psi_enc_offset": ("rad", "What the yaw encoder reads at the true zero (0: none)"),
}


def model_parameters(prefix_doc: str = "") -> tuple[Var, ...]:
    """FMU parameters for every field of :class:`PlantParameters`, defaults of the aero2 set.

    ``prefix_doc`` is put before each description (the controller's copy says it is a model).
    """
    defaults = PlantParameters()
    variables = []
    for name, (unit, doc) in PARAMETER_DOC.items():
        integer = name in INTEGER_PARAMETERS
        variables.append(parameter(
            name, getattr(defaults, name), None if integer else unit, prefix_doc + doc,
            check=PARAMETER_RULES[name], kind="Integer" if integer else "Real"))
    return tuple(variables)


def plant_parameters_of(slave: object) -> PlantParameters:
    """The :class:`PlantParameters` held in a slave's attributes."""
    return PlantParameters(**{name: getattr(slave, name) for name in PARAMETER_DOC})
