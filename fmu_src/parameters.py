"""Physical parameters of the Aero 2 model and the parameter-set files that hold them.

A parameter set is a TOML file whose keys are the plant FMU's parameter names
(``Jp, Jy, Dp, Dy, Kpp, Kpy, Kyp, Kyy, m_h, l_cm, g, K_sp, D_t, V_max`` and the optional
model features: the non-idealities of a real unit, each off by default). Three sets ship in
``fmu_src/parameter_sets``: ``paper`` (Table 1 as printed, not physically realisable),
``aero2`` (the real Aero 2, the FMU default) and ``aero2_hifi`` (aero2 with the effects a
real unit has: rotor lag, friction with stiction, encoder quantization).
Copy one, edit it, and pass its path wherever a set name is accepted.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from .exceptions import ParameterError

PARAMETER_SET_DIR = Path(__file__).parent / "parameter_sets"
MAX_COUNTS = 2**31 - 1
"""Encoder counts per revolution are FMI Integers (int32)."""
MAX_RATE_WINDOW = 1.0
"""s. A longer window of the rate channels is no rate sensor (and its history grows)."""
MAX_DELAY = 1.0
"""s. A transport delay longer than this is no Aero 2's (and its history grows)."""
MAX_REST_PITCH = 0.5
"""rad: a rest pitch beyond this is a bent beam, not an offset."""
PITCH_STOP = math.pi / 2
"""rad: the pitch end-stops' default (+- this): the beam cannot pitch past vertical on its
stand. Quanser documents no pitch range for the Aero 2 (labs keep within about 0.45 rad):
``theta_stop`` is for a unit's measured one (or inf: none, for a study of the equations
alone)."""


@dataclass(frozen=True)
class PlantParameters:
    """Parameters of the general Aero 2 model (see ``docs/model.md``).

    Attributes
    ----------
    Jp, Jy : float
        Pitch and yaw inertia about the pivot, kg*m^2 (Jy in level flight, theta = 0).
    Jy_pitch : float
        The part of the yaw inertia that turns with the beam, kg*m^2: the yaw inertia is
        Jy - Jy_pitch sin^2(theta) (+ the paper's m_h l_cm^2 cos^2 theta). It must be below
        Jy, so that the yaw inertia stays positive at every pitch; docs/model.md derives the
        Aero 2's value.
    Dp, Dy : float
        Viscous damping, N*m*s/rad.
    Kpp, Kpy, Kyp, Kyy : float
        Thrust gains Lambda, N/V (N*m/V when ``D_t`` = 1, as in the paper).
    m_h : float
        Point mass at distance ``l_cm`` from the pivot, kg (0 for the Aero 2).
    l_cm : float
        Distance of that mass from the pivot, m.
    g : float
        Gravitational acceleration, m/s^2.
    K_sp : float
        Pitch stiffness, N*m/rad: restoring torque ``K_sp*sin(theta)``.
    D_t : float
        Rotor arm, m: torque = ``D_t * Lambda * (sat(V) + d)``.
    V_max : float
        Motor voltage limit, V (``inf``: no limit).
    tau_rotor : float
        First-order rotor lag time constant, s (0: off).
    Fc_yaw : float
        Yaw Coulomb friction torque, N*m (0: off).
    omega_c_yaw : float
        Yaw rate over which the friction sign is smoothed by ``tanh``, rad/s.
    counts_pitch, counts_yaw : int
        Encoder counts per revolution used to quantize the measured angles (0: exact).
    rate_window : float
        Window of the rate channels' count difference, s (0: the exact rate); see
        :mod:`fmu_src.sensing` for the assumption behind it.
    Fc_pitch, omega_c_pitch : float
        Pitch Coulomb friction torque, N*m (0: off), and the pitch rate over which its sign
        is smoothed by ``tanh``, rad/s (as ``Fc_yaw``, ``omega_c_yaw``).
    Fs_pitch, Fs_yaw : float
        Static friction (stiction), N*m: the torque an axis at rest needs to break away
        (0: off, no sticking; else at least that axis' Coulomb level). An axis slower than
        its ``omega_c`` whose other torques stay within +-Fs sticks (:mod:`fmu_src.plant`).
    deadzone_p, deadzone_y : float
        Thrust dead zone of the front / rear rotor, V: a rotor voltage within +-deadzone
        gives no thrust, beyond it the thrust grows from 0 (0: off).
    reverse_thrust_p, reverse_thrust_y : float
        Thrust gain of the front / rear rotor turning backwards, as a share of its forward
        gain (1: symmetric; fixed-pitch propellers push less backwards).
    delay_command : float
        Transport delay of the motor voltages, s: the rotors get the command sent this long
        before (0: off). Any length, not only whole samples (:mod:`fmu_src.delays`).
    delay_measurement : float
        Transport delay of the encoder readings, s: the sensors report the angles of this
        long before (0: off).
    theta_rest : float
        Pitch at rest with no thrust, rad: the stiffness torque is K_sp sin(theta -
        theta_rest) (a centre of mass not exactly below the pivot; 0: level).
    theta_enc_offset, psi_enc_offset : float
        What the pitch / yaw encoder reads at the true zero angle, rad (a zero set away from
        level or from the yaw origin; 0: none).
    theta_stop : float
        The pitch end-stops, at +- this, rad (default :data:`PITCH_STOP`; at most pi, or inf
        for none): the beam meets one without rebound (:class:`fmu_src.plant.Aero2Plant`).
    """

    Jp: float = 0.0232
    Jy: float = 0.0238
    Jy_pitch: float = 0.0219
    Dp: float = 0.00199
    Dy: float = 0.00192
    Kpp: float = 0.00321
    Kpy: float = 0.00137
    Kyp: float = -0.00319
    Kyy: float = 0.00610
    m_h: float = 0.0
    l_cm: float = 0.0
    g: float = 9.81
    K_sp: float = 0.00744
    D_t: float = 0.16743
    V_max: float = 24.0
    tau_rotor: float = 0.0
    Fc_yaw: float = 0.0
    omega_c_yaw: float = 0.01
    counts_pitch: int = 0
    counts_yaw: int = 0
    rate_window: float = 0.0
    Fc_pitch: float = 0.0
    omega_c_pitch: float = 0.01
    Fs_pitch: float = 0.0
    Fs_yaw: float = 0.0
    deadzone_p: float = 0.0
    deadzone_y: float = 0.0
    reverse_thrust_p: float = 1.0
    reverse_thrust_y: float = 1.0
    delay_command: float = 0.0
    delay_measurement: float = 0.0
    theta_rest: float = 0.0
    theta_enc_offset: float = 0.0
    psi_enc_offset: float = 0.0
    theta_stop: float = PITCH_STOP

    def __post_init__(self) -> None:
        problem = first_problem(self)
        if problem is not None:
            raise ParameterError(problem)

    @property
    def thrust_determinant(self) -> float:
        """det(Lambda) = Kpp*Kyy - Kpy*Kyp, (N/V)^2; the law of eq. 25 needs it non-zero."""
        return self.Kpp * self.Kyy - self.Kpy * self.Kyp

    def as_dict(self) -> dict[str, float]:
        """The parameters by FMU variable name."""
        return asdict(self)

    def with_values(self, **values: Any) -> "PlantParameters":
        """A copy with some parameters replaced (validated like the original)."""
        unknown = set(values) - set(PARAMETER_NAMES)
        if unknown:
            raise ParameterError(f"unknown plant parameter {sorted(unknown)[0]!r}")
        return replace(self, **values)


PARAMETER_NAMES = tuple(f.name for f in fields(PlantParameters))
INTEGER_PARAMETERS = ("counts_pitch", "counts_yaw")

# Each rule: (names, test, requirement as said in an error message).
_RULES = (
    (("Jp", "Jy", "g", "omega_c_yaw", "omega_c_pitch", "D_t"),
     lambda v: math.isfinite(v) and v > 0, "> 0"),
    (("Dp", "Dy", "m_h", "l_cm", "K_sp", "tau_rotor", "Fc_yaw", "Jy_pitch", "Fc_pitch",
      "Fs_pitch", "Fs_yaw", "deadzone_p", "deadzone_y", "reverse_thrust_p", "reverse_thrust_y"),
     lambda v: math.isfinite(v) and v >= 0, ">= 0"),
    (("rate_window",), lambda v: 0 <= v <= MAX_RATE_WINDOW, f"in [0, {MAX_RATE_WINDOW:g}] s"),
    (("delay_command", "delay_measurement"), lambda v: 0 <= v <= MAX_DELAY,
     f"in [0, {MAX_DELAY:g}] s"),
    (("theta_rest",), lambda v: abs(v) <= MAX_REST_PITCH, f"within +-{MAX_REST_PITCH:g} rad"),
    (("theta_enc_offset", "psi_enc_offset"), lambda v: abs(v) <= math.pi, "within +-pi rad"),
    (("theta_stop",), lambda v: 0 < v <= math.pi or v == math.inf, "in (0, pi] rad (inf for none)"),
    (("Kpp", "Kpy", "Kyp", "Kyy"), math.isfinite, "finite"),
    (("V_max",), lambda v: v > 0 and not math.isnan(v), "> 0 (inf for no limit)"),
    (INTEGER_PARAMETERS, lambda v: 0 <= v <= MAX_COUNTS, f"in [0, {MAX_COUNTS}]"),
)
PARAMETER_RULES: dict[str, tuple[Any, str]] = {
    name: (test, text) for names, test, text in _RULES for name in names
}


def first_problem(params: PlantParameters) -> str | None:
    """The first invalid value of ``params`` as a one-line message, or None if all are valid."""
    for name in PARAMETER_NAMES:
        value = getattr(params, name)
        test, text = PARAMETER_RULES[name]
        kind = int if name in INTEGER_PARAMETERS else (int, float)
        if isinstance(value, bool) or not isinstance(value, kind) or not test(value):
            return f"plant parameter {name} = {value!r} is invalid: must be {text}"
    for axis in ("pitch", "yaw"):
        static, coulomb = getattr(params, f"Fs_{axis}"), getattr(params, f"Fc_{axis}")
        if 0 < static < coulomb:
            return (f"plant parameter Fs_{axis} = {static!r} is invalid: the static friction "
                    f"must be 0 (off) or at least the Coulomb level Fc_{axis} = {coulomb!r}")
    if params.Jy_pitch >= params.Jy:
        return (f"plant parameter Jy_pitch = {params.Jy_pitch!r} is invalid: must be below "
                f"Jy = {params.Jy!r} (the yaw inertia Jy - Jy_pitch sin^2(theta) must stay "
                f"positive at every pitch)")
    return None


def available_sets() -> list[str]:
    """Names of the parameter sets that ship with the project."""
    return sorted(p.stem for p in PARAMETER_SET_DIR.glob("*.toml"))


def resolve_set_path(name_or_path: str | Path) -> Path:
    """The file of a shipped set name (``aero2``) or of a path to a TOML file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ParameterError(f"{candidate}: parameter file not found")
        return candidate
    shipped = PARAMETER_SET_DIR / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ParameterError(
            f"unknown parameter set {str(name_or_path)!r}: "
            f"use one of {', '.join(available_sets())} or a path to a .toml file"
        )
    return shipped


MAX_SET_BYTES = 16 * 2 ** 20
"""The largest parameter-set file read (a set is under 4 kB): a larger one is refused before
it is read."""


def load_parameter_set(name_or_path: str | Path) -> PlantParameters:
    """Read a parameter set by shipped name or file path.

    Every key must be a plant parameter name (``description`` is also allowed); missing keys
    take the ``aero2`` defaults of :class:`PlantParameters`.

    Raises
    ------
    ParameterError
        Naming the file and the key, for an unknown key, a wrong type or an invalid value.
    """
    path = resolve_set_path(name_or_path)
    try:
        if path.stat().st_size > MAX_SET_BYTES:
            raise ParameterError(f"{path}: {path.stat().st_size / 2 ** 20:.0f} MiB is no "
                                 f"parameter set (at most {MAX_SET_BYTES // 2 ** 20} MiB)")
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    return parameters_from_mapping(data, source=str(path))


def parameters_from_mapping(data: dict[str, Any], source: str = "parameters") -> PlantParameters:
    """Build :class:`PlantParameters` from a mapping, with errors that name ``source`` and key."""
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key == "description":
            continue
        if key not in PARAMETER_NAMES:
            raise ParameterError(f"{source}: unknown parameter {key!r}")
        integer = key in INTEGER_PARAMETERS
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            wanted = "an integer" if integer else "a number"
            raise ParameterError(f"{source}: {key} must be {wanted}, got {value!r}")
        try:
            values[key] = value if integer else float(value)
        except OverflowError:
            raise ParameterError(f"{source}: {key} = {str(value)[:20]}...: beyond the range of "
                                 f"a float") from None
    try:
        return PlantParameters(**values)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
