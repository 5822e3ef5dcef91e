"""The replay's plots: recorded against simulated angles open loop (free and restarted), the
difference's spectrum, and the closed loop's angles and voltages."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt  # noqa: E402

from .format import Log  # noqa: E402

LABELS = {"open_loop": "open loop, free", "open_loop_restarted": "open loop, restarted",
          "closed_loop": "closed loop"}
AXES = (("theta", "pitch theta (rad)"), ("psi", "yaw psi (rad)"))


def plot_replay(runs: dict, loop, log: Log, out: Path, twin: str) -> list[Path]:
    """Write replay_open_loop.png, replay_spectrum.png and, with a closed loop (``loop``),
    replay_closed_loop.png into ``out``; ``runs`` maps a run's name to its
    :class:`~cosim.logs.replay.Comparison`."""
    written = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True, constrained_layout=True)
    fig.suptitle(f"{log.path.name}: the twin ({twin}) driven by the log's voltages")
    for i, (axis, label) in enumerate(AXES):
        axes[0, i].plot(log.t, log[axis], "k", lw=1.0, label="recorded")
        for name in ("open_loop", "open_loop_restarted"):
            c = runs[name]
            axes[0, i].plot(c.t, c.simulated[:, i], lw=0.9, label=LABELS[name])
            axes[1, i].plot(c.t, c.simulated[:, i] - c.recorded[:, i], lw=0.9, label=LABELS[name])
        axes[0, i].set_ylabel(label)
        axes[1, i].set_ylabel("twin - recorded (rad)")
        axes[1, i].set_xlabel("time (s)")
        for ax in axes[:, i]:
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
    written.append(_save(fig, out / "replay_open_loop.png"))

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    fig.suptitle("spectrum of the difference twin - recorded")
    for i, (axis, label) in enumerate(AXES):
        for name, c in runs.items():
            frequency, density = c.spectrum
            keep = frequency > 0
            axes[i].plot(frequency[keep], density[keep, i], lw=0.9, label=LABELS[name])
        axes[i].set_xscale("log")
        if any(np.any(c.spectrum[1][:, i] > 0) for c in runs.values()):  # an exact replay has none
            axes[i].set_yscale("log")
        axes[i].set_title(label)
        axes[i].set_xlabel("frequency (Hz)")
        axes[i].set_ylabel("amplitude spectral density (rad/sqrt(Hz))")
        axes[i].grid(alpha=0.3, which="both")
        axes[i].legend(loc="best", fontsize=8)
    written.append(_save(fig, out / "replay_spectrum.png"))

    if loop is not None:
        n = len(runs["closed_loop"].t)
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True, constrained_layout=True)
        fig.suptitle(f"closed loop: scenario {loop.scenario.name}, controller {loop.controller}: "
                     f"unit (recorded) against twin")
        for i, (axis, label) in enumerate(AXES):
            axes[0, i].plot(log.t[:n], log[axis][:n], "k", lw=1.0, label="recorded")
            axes[0, i].plot(loop.columns["t"][:n], loop.columns[axis][:n], lw=0.9, label="twin")
            axes[0, i].set_ylabel(label)
        for i, volts in enumerate(("Vp", "Vy")):
            axes[1, i].plot(log.t[:n], log[volts][:n], "k", lw=0.6, label="recorded")
            axes[1, i].plot(loop.columns["t"][:n], loop.columns[volts][:n], lw=0.6, label="twin")
            axes[1, i].set_ylabel(f"{volts} (V)")
            axes[1, i].set_xlabel("time (s)")
        for ax in np.ravel(axes):
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        written.append(_save(fig, out / "replay_closed_loop.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
