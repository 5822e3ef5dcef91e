"""Gain, phase and delay margins of a loop transfer function, with python-control.

The margins come from ``control.stability_margins`` on the loop's frequency response over a
dense grid of the caller's (an FRD: crossovers found by root-finding on the interpolated
response). Given the state-space loop itself, python-control first converts it to a
transfer function, polynomials in z, and these loops have two dozen states with poles at and
near z = 1 (the integrators, the pitch's lightly damped swing), where the polynomials' roots
are lost to rounding: for the lab scenario's pitch loop, whose response crosses |L| = 1 once,
near 3.2 rad/s with 36 deg, that gave -2.7 deg at 164 rad/s in one run and 0.03 deg at
1.4 rad/s in another.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

GRID_POINTS = 1500
"""Points of the grid: 250 per decade, where 1000 in all already give the lab scenario's
margins to 1e-7 (the crossovers are refined by root-finding between them)."""
LOWEST_FREQUENCY = 1e-3
"""rad/s: the grid's lower end, below every crossover of these loops (the references' 0.31
rad/s is the slowest motion a scenario asks for)."""
NYQUIST_FRACTION = 0.999
"""The grid ends this close below the Nyquist frequency pi/h, where a discrete loop's
response folds back."""


def frequency_grid(h: float, points: int = GRID_POINTS,
                   highest: float | None = None) -> np.ndarray:
    """Log-spaced frequencies (rad/s) from :data:`LOWEST_FREQUENCY` to just below the
    Nyquist frequency pi/h of a loop sampled at ``h`` s (``highest`` for a continuous one,
    h = 0)."""
    top = highest if highest is not None else NYQUIST_FRACTION * math.pi / h
    return np.logspace(math.log10(LOWEST_FREQUENCY), math.log10(top), points)


@dataclass(frozen=True)
class Margins:
    """The margins of one loop L (closed by negative feedback, 1 + L = 0).

    Attributes
    ----------
    phase_margin_deg : float
        180 deg + the phase of L where |L| = 1, at the crossover of the smallest |margin|.
    crossover_rad_s : float
        That gain crossover frequency (nan: |L| never crosses 1).
    gain_margin_db : float
        -20 log10 |L| where L's phase crosses -180 deg, at the phase crossover closest to
        0 dB either way: negative when a gain reduction by that much destabilises (a loop
        with integrators is conditionally stable); inf without a phase crossover.
    phase_crossover_rad_s : float
        That phase crossover frequency (nan: none).
    delay_margin_s : float
        The smallest phase margin / crossover frequency over every gain crossover: the added
        delay that takes that crossover's phase to -180 deg (negative when its phase margin
        is; nan without a crossover).
    stability_margin : float
        min |1 + L|, the distance of the Nyquist curve from -1, at ``stability_margin_rad_s``.
    crossovers : tuple of (float, float)
        Every gain crossover: (rad/s, phase margin deg).
    phase_crossovers : tuple of (float, float)
        Every phase crossover: (rad/s, gain margin dB).
    """

    phase_margin_deg: float
    crossover_rad_s: float
    gain_margin_db: float
    phase_crossover_rad_s: float
    delay_margin_s: float
    stability_margin: float
    stability_margin_rad_s: float
    crossovers: tuple[tuple[float, float], ...]
    phase_crossovers: tuple[tuple[float, float], ...]


def _db(gain: float) -> float:
    return 20.0 * math.log10(gain) if gain > 0 else -math.inf


def frequency_response(loop: ct.LTI, omega: np.ndarray) -> ct.FrequencyResponseData:
    """The frequency response of ``loop`` (continuous, or discrete with its ``dt``) at
    ``omega`` (rad/s, increasing; it must cover every crossover: :func:`frequency_grid`),
    what :func:`loop_margins` and the plots take."""
    return ct.frd(loop, omega)


def _smallest(values: np.ndarray) -> int | None:
    """The index of the smallest of ``values``; None when none is finite."""
    return int(np.argmin(values)) if np.isfinite(values).any() else None


def loop_margins(response: ct.FrequencyResponseData) -> Margins:
    """The margins of a SISO loop from its :func:`frequency_response`. Of several
    crossovers, the one reported is the one python-control reports without ``returnall``:
    the smallest |phase margin|, the gain margin closest to 0 dB, the smallest |1 + L|."""
    gms, pms, sms, wpcs, wgcs, wss = (np.asarray(v, dtype=float) for v in
                                      ct.stability_margins(response, returnall=True))
    with np.errstate(divide="ignore"):  # a gain margin of inf (|L| = 0 there) is no crossing
        gm_at = _smallest(np.abs(np.log(gms)))
    pm_at, sm_at = _smallest(np.abs(pms)), _smallest(sms)
    delays = np.radians(pms) / wgcs
    return Margins(
        phase_margin_deg=math.inf if pm_at is None else float(pms[pm_at]),
        crossover_rad_s=math.nan if pm_at is None else float(wgcs[pm_at]),
        gain_margin_db=math.inf if gm_at is None else _db(float(gms[gm_at])),
        phase_crossover_rad_s=math.nan if gm_at is None else float(wpcs[gm_at]),
        delay_margin_s=float(delays.min()) if len(delays) else math.nan,
        stability_margin=math.inf if sm_at is None else float(sms[sm_at]),
        stability_margin_rad_s=math.nan if sm_at is None else float(wss[sm_at]),
        crossovers=tuple((float(w), float(p)) for w, p in zip(wgcs, pms)),
        phase_crossovers=tuple((float(w), _db(float(g))) for w, g in zip(wpcs, gms)))
