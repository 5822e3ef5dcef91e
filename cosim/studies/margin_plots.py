"""The region plot of a margin study: for each controller, where over the swept parameter
pair it meets the bounds. A 2-D grid is one panel per controller, a cell per run: green
when it passes, orange when an angle's steady error exceeds the bound, purple when an angle
oscillates beyond the limit cycle threshold, red when a motor rides the voltage limit too
long, grey when the run failed (:meth:`MarginCriteria.verdict` says which comes first);
each cell shows the worse steady error over the bound, the nominal point is framed. A 1-D
sweep is one line per controller of that ratio, with the bound at 1."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from .file import Study  # noqa: E402
from .margin_part import Part  # noqa: E402
from .margins import BOUND_METRICS, OSCILLATION_METRICS, SATURATION_METRICS  # noqa: E402
from .results import read_table  # noqa: E402


PASS, OVER_BOUND, OSCILLATING, SATURATED, FAILED, MISSING = range(6)
VERDICTS = {"pass": PASS, "over_bound": OVER_BOUND, "oscillating": OSCILLATING,
            "saturated": SATURATED, "failed": FAILED}
COLOURS = ListedColormap(["#4caf50", "#ff9800", "#8e24aa", "#e53935", "#9e9e9e", "#ffffff"])


def _cells(study: Study, part: Part, axes) -> tuple[np.ndarray, np.ndarray]:
    """Per grid point: its class (PASS ...) and the worse steady error over the bound."""
    table = read_table(part.out_dir / "runs.csv")
    shape = tuple(len(v) for _, v in axes)
    kind = np.full(shape, MISSING)
    ratio = np.full(shape, np.nan)
    for i, status in enumerate(table.get("status", [])):
        index = tuple(int(np.argmin([abs(float(v) - table[name][i]) for v in values]))
                      for name, values in axes)
        metrics = {name: float(table[name][i])
                   for name in (*BOUND_METRICS, *SATURATION_METRICS, *OSCILLATION_METRICS)}
        ratio[index] = max(metrics[m] for m in BOUND_METRICS) / study.margins.bound
        kind[index] = VERDICTS[study.margins.verdict(status, metrics)]
    return kind, ratio


def _axis(study: Study, axis: int, nominal: dict[str, float]) -> tuple[str, list[str]]:
    """The label and tick labels of a grid axis: factor axes in factors of their nominal."""
    name, values = study.grid[axis]
    if name in study.factor_axes:
        return f"{name} (x {nominal[name]:.3g})", [f"{float(v):g}x" for v in values]
    return name, [f"{float(v):.3g}" for v in values]


def plot_region(study: Study, parts: list[Part], path: Path) -> Path:
    """``region.png`` of ``study`` over its ``parts`` (one per controller)."""
    axes = study.axis_values(parts[0].prepared.nominal)
    nominal = parts[0].prepared.nominal
    if len(axes) == 1:
        return _plot_line(study, parts, axes, path)
    (x_name, x_values), (y_name, y_values) = axes
    fig, panels = plt.subplots(1, len(parts), figsize=(3.6 * len(parts) + 0.6, 3.8),
                               constrained_layout=True, squeeze=False)
    for ax, part in zip(panels[0], parts):
        kind, ratio = _cells(study, part, axes)
        ax.imshow(kind.T, origin="lower", cmap=COLOURS, vmin=0, vmax=MISSING, aspect="auto")
        for (i, j), r in np.ndenumerate(ratio):
            if np.isfinite(r):
                ax.text(i, j, f"{r:.2g}", ha="center", va="center", fontsize=6)
        nx = int(np.argmin([abs(float(v) - nominal[x_name]) for v in x_values]))
        ny = int(np.argmin([abs(float(v) - nominal[y_name]) for v in y_values]))
        ax.add_patch(Rectangle((nx - 0.5, ny - 0.5), 1, 1, fill=False, lw=2, ec="k"))
        (x_label, x_ticks), (y_label, y_ticks) = _axis(study, 0, nominal), _axis(study, 1, nominal)
        ax.set_xticks(range(len(x_values)), x_ticks, rotation=45, fontsize=7)
        ax.set_yticks(range(len(y_values)), y_ticks, fontsize=7)
        ax.set_xlabel(x_label, fontsize=8)
        ax.set_title(part.controller, fontsize=9)
    panels[0][0].set_ylabel(y_label, fontsize=8)
    fig.suptitle(f"{study.name}: green meets the bounds (steady |e| <= {study.margins.bound:g} "
                 f"rad on both true angles), orange exceeds them, purple oscillates (more than "
                 f"{study.margins.max_oscillation:g} rad), red rides the voltage limit, grey "
                 f"failed\ncells: worse steady |e| / bound; frame: the nominal plant",
                 fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_line(study: Study, parts: list[Part], axes, path: Path) -> Path:
    (name, values), = axes
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    x = np.array([float(v) for v in values])
    for part in parts:
        kind, ratio = _cells(study, part, axes)
        line, = ax.plot(x, ratio, "o-", label=part.controller)
        bad = kind != PASS
        ax.plot(x[bad], ratio[bad], "x", color=line.get_color(), ms=9)
    ax.axhline(1.0, color="k", lw=1, ls="--")
    ax.axvline(parts[0].prepared.nominal[name], color="grey", lw=1, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel(name)
    ax.set_ylabel("worse steady |e| / bound (x: fails)")
    ax.set_title(study.name)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
