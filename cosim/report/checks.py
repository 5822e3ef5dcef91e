"""The default study's own bounds (``python -m cosim``): what a run of each of its cases must
meet, judged on the true angles, and what the linearised loop must keep; the checks a run or
a loop fails. The README states these bounds, the default job prints them, the tests check
the shipped run against them, and the claims study's power table asks which weakened
controllers fail them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .oscillation import MAX_OSCILLATION

MIN_DELAY_MARGIN = 0.020
"""s: the least delay margin either axis' loop must keep (``python -m cosim linear`` on the
undisturbed case): 10 samples at 500 Hz, room for what a lab's loop adds to the model's
(USB transfers, the PC's timing, an amplifier), which the shipped model does not have."""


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
    oscillation : float
        rad: the largest sustained oscillation either true angle may keep in the steady
        window (a limit cycle beyond it fails, whatever the error bound says).
    """

    steady: float
    settling: float = 3.0
    saturated: float = 0.0
    oscillation: float = MAX_OSCILLATION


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
        cycle = metrics.get(f"{axis}.oscillation_amplitude", math.nan)
        if not cycle <= bounds.oscillation:
            failed.append(f"{axis} oscillates by {cycle:.3g} rad > {bounds.oscillation:g}")
    for motor in ("Vp", "Vy"):
        share = metrics.get(f"{motor}.saturated_fraction", math.nan)
        if not share <= bounds.saturated:
            failed.append(f"{motor} at the limit in {100 * share:.2g} % of the run")
    return failed


def margin_failures(delay_margins: dict[str, float], growing: bool,
                    least: float = MIN_DELAY_MARGIN) -> list[str]:
    """The margin checks the linearised loop fails: a closed-loop mode that grows (outside
    the unit circle), or an axis' delay margin (s) below ``least`` (nan: no crossover, no
    margin to judge)."""
    failed = ["the linearised closed loop is unstable"] if growing else []
    for axis, margin in delay_margins.items():
        if math.isfinite(margin) and margin < least:
            failed.append(f"delay margin {axis} {1000 * margin:.3g} ms < {1000 * least:g} ms")
    return failed
