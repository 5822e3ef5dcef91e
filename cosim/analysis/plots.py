"""Bode and Nyquist plots of the axes' loop transfer functions (python-control's plots,
matplotlib's Agg backend: no display needed)."""
from __future__ import annotations

import math
from pathlib import Path

import control as ct
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from .margins import Margins  # noqa: E402

NYQUIST_RADIUS = 4.0
"""|L| beyond which the Nyquist curve is drawn scaled onto this circle (python-control's
max_curve_magnitude): the integrators make |L| grow without bound at low frequency, and the
margins are read near -1."""


def _save(figure, path: Path) -> None:
    figure.savefig(path, dpi=110)
    plt.close(figure)


def bode_figure(responses: dict[str, ct.FrequencyResponseData], margins: dict[str, Margins],
                title: str, path: Path) -> None:
    """Bode plot of each axis' loop from its frequency response (dB, deg), its crossover
    marked, written to ``path``."""
    plot = ct.bode_plot(list(responses.values()), dB=True, label=list(responses),
                        title=title, display_margins=False)
    magnitude_axes, phase_axes = plot.axes[0, 0], plot.axes[1, 0]
    for i, ((axis, m), line) in enumerate(zip(margins.items(), plot.lines[0, 0])):
        if not math.isfinite(m.crossover_rad_s):  # |L| never crosses 1: nothing to mark
            continue
        color = line.get_color()
        for ax in (magnitude_axes, phase_axes):
            ax.axvline(m.crossover_rad_s, color=color, linestyle=":", linewidth=1)
        text = f"{axis}: {m.phase_margin_deg:.1f} deg at {m.crossover_rad_s:.2f} rad/s"
        phase_axes.annotate(text, (m.crossover_rad_s, m.phase_margin_deg - 180.0), color=color,
                            fontsize=8, xytext=(6, 6 - 16 * i), textcoords="offset points")
    magnitude_axes.axhline(0.0, color="grey", linewidth=0.8)
    phase_axes.axhline(-180.0, color="grey", linewidth=0.8)
    _save(plot.figure, path)


def nyquist_figure(loops: dict[str, ct.LTI], omega, title: str, path: Path) -> None:
    """Nyquist plot of each axis' loop over ``omega`` (rad/s) near -1 (|L| above
    :data:`NYQUIST_RADIUS` drawn on that circle), the unit circle and -1 marked, written to
    ``path``."""
    figure, ax = plt.subplots(figsize=(6.4, 6.4))
    # The loops have poles on the unit circle (integrators), so the contour's count of
    # encirclements is not the criterion here: stability is read from the eigenvalues.
    # Positive frequencies only (the mirror image adds nothing near -1).
    ct.nyquist_plot(list(loops.values()), omega, label=list(loops), ax=ax,
                    unit_circle=True, max_curve_magnitude=NYQUIST_RADIUS, mirror_style=False,
                    warn_nyquist=False, warn_encirclements=False)
    ax.set_xlim(-NYQUIST_RADIUS - 0.5, 1.5)
    ax.set_ylim(-NYQUIST_RADIUS - 0.5, 1.5)
    ax.set_title(f"Nyquist plot, {title} (|L| > {NYQUIST_RADIUS:g} drawn on that circle)",
                 fontsize=10)
    _save(figure, path)
