"""What the identification can fit: each parameter's typical size on an Aero 2, physical
bounds and what a log must excite to pin it; the default choice; the sets the fit starts
from and takes the sensors from."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Free:
    """A parameter the identification can fit."""

    typical: float
    """Its size on an Aero 2 (units of the parameter): the scale of the fit, the size of its
    finite-difference steps, and the start when the start set has it off (0)."""
    lower: float
    upper: float
    needs: tuple[str, ...]
    """What the log must excite: the angles ``theta``, ``psi`` it acts on, the motors
    ``Vp``, ``Vy`` it multiplies."""
    unit: str


FREE = {
    "K_sp": Free(0.00744, 0.0, 0.1, ("theta",), "N*m/rad"),
    "Kpp": Free(0.00321, 1e-5, 0.05, ("theta", "Vp"), "N/V"),
    "Kpy": Free(0.00137, -0.05, 0.05, ("theta", "Vy"), "N/V"),
    "Kyp": Free(0.00319, -0.05, 0.05, ("psi", "Vp"), "N/V"),
    "Kyy": Free(0.0061, 1e-5, 0.05, ("psi", "Vy"), "N/V"),
    "Dp": Free(0.00199, 0.0, 0.05, ("theta",), "N*m*s/rad"),
    "Dy": Free(0.00192, 0.0, 0.05, ("psi",), "N*m*s/rad"),
    "Fc_pitch": Free(3e-4, 0.0, 0.05, ("theta",), "N*m"),
    "Fs_pitch": Free(5e-4, 0.0, 0.05, ("theta",), "N*m"),
    "Fc_yaw": Free(0.003, 0.0, 0.05, ("psi",), "N*m"),
    "Fs_yaw": Free(0.009, 0.0, 0.05, ("psi",), "N*m"),
    "tau_rotor": Free(0.165, 0.02, 1.0, (), "s"),
    "delay_command": Free(0.004, 0.0, 0.05, (), "s"),
    "Jp": Free(0.0232, 0.002, 0.5, ("theta",), "kg*m^2"),
    "Jy": Free(0.0238, 0.0225, 0.5, ("psi",), "kg*m^2"),
    "theta_rest": Free(0.05, -0.5, 0.5, ("theta",), "rad"),
    "deadzone_p": Free(0.3, 0.0, 5.0, ("Vp",), "V"),
    "deadzone_y": Free(0.3, 0.0, 5.0, ("Vy",), "V"),
    "reverse_thrust_p": Free(1.0, 0.0, 2.0, ("Vp",), "1"),
    "reverse_thrust_y": Free(1.0, 0.0, 2.0, ("Vy",), "1"),
}
"""What ``--params`` may name. Left out: ``Jy_pitch`` (it must stay below Jy), ``D_t`` (only
D_t Lambda acts: the thrust gains carry it), the measurement delay (with the segments'
states fitted it is the command delay again: ``delay_command`` is the loop's whole
transport delay) and the encoders' zero offsets (a segment starts from the log's angles, so
the yaw's offset changes nothing and the pitch's is ``theta_rest`` as the encoder sees it).
``Jy``'s lower bound keeps it above the start set's Jy_pitch."""
DEFAULT_PARAMETERS = ("K_sp", "Kpp", "Kpy", "Kyp", "Kyy", "Dp", "Dy", "Fc_yaw", "Fs_yaw",
                      "tau_rotor", "delay_command")
START_SET = "aero2"
"""The fit starts from this set (a free parameter it has off starts at its typical size)
and the result keeps its other values."""
SENSOR_SET = "aero2_hifi"
"""The identified set's encoders and rate channels: the Aero 2's hardware, not fitted."""
