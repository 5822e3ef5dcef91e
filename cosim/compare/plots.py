"""Overlay plots of ``python -m cosim compare``: one run of a case (noise seed 1, first
plant draw), every controller (its best tuning) on the same axes."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_overlays(case: str, runs: dict[str, dict[str, np.ndarray]], out_dir: Path) -> list[Path]:
    """overlay_<case>_<axis>.png (error and voltage per controller) for theta and psi."""
    written = []
    for axis, volt, label in (("theta", "Vp", "pitch"), ("psi", "Vy", "yaw")):
        fig, (err, vol) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, constrained_layout=True)
        for controller, c in runs.items():
            err.plot(c["time"], c[axis] - c[f"{axis}_ref"], lw=1.0, label=controller)
            vol.plot(c["time"], c[volt], lw=0.8, label=controller)
        err.set_ylabel(f"e_{axis} (rad)")
        vol.set_ylabel(f"{volt} (V)")
        vol.set_xlabel("time (s)")
        for ax in (err, vol):
            ax.grid(alpha=0.3)
        err.legend(loc="upper right", ncol=len(runs))
        fig.suptitle(f"{case}: {label} error and motor voltage, every controller")
        path = out_dir / f"overlay_{case}_{axis}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
