"""PNG plots of a run in the style of the paper's figures 2-6, one function per figure.

Which figures a run gets is decided by :func:`cosim.report.plot_worker.figures_of` without
importing matplotlib; :func:`draw` draws one, in this process or in the plot worker.
"""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: the master runs headless
import matplotlib.pyplot as plt  # noqa: E402

from .plot_points import AXES as _AXES  # noqa: E402
from .plot_points import PlotPoints  # noqa: E402


def _figure(title: str):
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
    fig.suptitle(title)
    axes[-1].set_xlabel("time (s)")
    return fig, axes


def draw(figure: str, name: str, points: PlotPoints, path: Path) -> Path:
    """Draw ``figure`` (a key of :data:`DRAWERS`) of the run ``name`` from ``points`` into
    the PNG file ``path``, put in place whole."""
    return _save(DRAWERS[figure](name, points), path)


def _tracking(name: str, points: PlotPoints):
    fig, axes = _figure(f"{name}: tracking (paper figs. 2, 5)")
    for ax, (axis, label, unit) in zip(axes, _AXES):
        ax.plot(*points.line(f"{axis}_ref"), "k--", lw=1.2, label="reference")
        ax.plot(*points.line(f"{axis}_shown"), lw=1.2, label="true")
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
    return fig


def _errors(name: str, points: PlotPoints):
    fig, axes = _figure(f"{name}: tracking error")
    for ax, (axis, label, unit) in zip(axes, _AXES):
        ax.plot(*points.line(f"e_{axis}"), lw=1.0)
        ax.set_ylabel(f"e_{axis} ({unit})")
        ax.grid(alpha=0.3)
    return fig


def _voltages(name: str, points: PlotPoints):
    fig, axes = _figure(f"{name}: motor voltages (paper figs. 3, 6)")
    for ax, (volt, label) in zip(axes, (("Vp", "front (pitch)"), ("Vy", "rear (yaw)"))):
        ax.plot(*points.line(volt), lw=1.0)
        ax.set_ylabel(f"{volt} (V), {label}")
        ax.grid(alpha=0.3)
    return fig


def _disturbances(name: str, points: PlotPoints):
    fig, axes = _figure(f"{name}: disturbances (paper fig. 4)")
    for ax, volt in zip(axes, ("dVp", "dVy")):
        ax.step(*points.line(volt), where="post", lw=0.8)
        ax.set_ylabel(f"{volt} (V)")
        ax.grid(alpha=0.3)
    return fig


def _sensing(name: str, points: PlotPoints):
    """Per axis, the true angle beside the one the controller was given, and the true rate
    beside the estimated one, over :data:`~cosim.report.plot_points.SENSING_WINDOW`."""
    c = points.sensing()
    t = c["time"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 5.5), sharex=True, constrained_layout=True)
    fig.suptitle(f"{name}: what the controller is given against the truth")
    for column, (axis, label, unit) in enumerate(_AXES):
        angle, rate = axes[0][column], axes[1][column]
        angle.plot(t, c[f"{axis}_true"], "k", lw=1.4, label="true")
        angle.step(t, c[axis], where="post", lw=0.9, label="measured")
        angle.set_ylabel(f"{label} ({unit})")
        rate.plot(t, c[f"{axis}_dot_true"], "k", lw=1.4, label="true")
        rate.plot(t, c[f"{axis}_dot"], lw=0.9, label="estimated")
        rate.set_ylabel(f"{label} rate ({unit}/s)")
        rate.set_xlabel("time (s)")
        for ax in (angle, rate):
            ax.grid(alpha=0.3)
            ax.legend(loc="best")
    return fig


def _lyapunov(name: str, points: PlotPoints):
    """V = 1/2 s^T M s, and its rate over each step against -sum gamma_i s_i sigma(s_i),
    the rate the law gives it with a perfect model: where the measured rate is above, the
    reaching condition of the paper's proof does not hold (the model, the estimator, the
    lag or the limit)."""
    fig, axes = _figure(f"{name}: Lyapunov function (paper eqs. 14-20)")
    top, bottom = axes
    top.plot(*points.line("lyapunov_V"), lw=1.0)
    top.set_yscale("symlog", linthresh=1e-9)
    top.set_ylabel("V = 1/2 s'Ms (J)")
    bottom.plot(*points.line("lyapunov_V_dot"), lw=0.8, label="V' measured (per step)")
    bottom.plot(*points.line("reaching_rate"), lw=1.0, label="-sum gamma s sigma(s)")
    bottom.set_yscale("symlog", linthresh=1e-6)
    bottom.set_ylabel("rate (W)")
    bottom.legend(loc="upper right")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


DRAWERS = {"tracking": _tracking, "errors": _errors, "voltages": _voltages,
           "sensing": _sensing, "disturbances": _disturbances, "lyapunov": _lyapunov}
"""Figure name (its PNG file's stem) -> the function that draws it."""


def _save(fig, path: Path) -> Path:
    # Under a private name, then renamed: a stopped run leaves no cut-short plot.
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        fig.savefig(partial, dpi=110, format="png")
        os.replace(partial, path)
    finally:
        plt.close(fig)
        partial.unlink(missing_ok=True)
    return path
