"""The default study's own bounds (``python -m cosim``): what a run of each of its cases must
meet, judged on the true angles, and the checks it fails. The README states these bounds,
the tests check the shipped run against them, and the claims study's power table asks which
weakened controllers fail them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CaseBounds:
    """The bounds of one case of the default study.

    Attributes
    ----------
    steady : float
        rad: steady-state |e| of both true angles below this (the paper's 0.05 undisturbed,
        0.08 disturbed).
    settling : float
        s: both axes settled into the band within this (the paper: about 2 s).
    saturated : float
        The largest share of the run either motor may spend at the voltage limit (0: none).
    """

    steady: float
    settling: float = 3.0
    saturated: float = 0.0


DEFAULT_BOUNDS = {"undisturbed": CaseBounds(0.05), "disturbed": CaseBounds(0.08)}
"""The bounds of the default study's cases, by scenario name."""


def failed_checks(bounds: CaseBounds, metrics: dict[str, float]) -> list[str]:
    """The checks a run with these flat metrics fails, as short phrases (empty: it meets
    every bound). A metric that is nan fails its check."""
    failed = []
    for axis in ("theta", "psi"):
        steady = metrics.get(f"{axis}.steady_state_band", math.nan)
        if not steady < bounds.steady:
            failed.append(f"steady |e| {axis} {steady:.3g} rad >= {bounds.steady:g}")
        settling = metrics.get(f"{axis}.settling_time", math.nan)
        if not settling <= bounds.settling:
            failed.append(f"settling {axis} {settling:.3g} s > {bounds.settling:g}")
    for motor in ("Vp", "Vy"):
        share = metrics.get(f"{motor}.saturated_fraction", math.nan)
        if not share <= bounds.saturated:
            failed.append(f"{motor} at the limit in {100 * share:.2g} % of the run")
    return failed
