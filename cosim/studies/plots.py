"""PNG plots of a study: a heat map per metric for a 2-D grid, a line for a 1-D grid (with
the 5-95 % band of the Monte Carlo samples), histograms and empirical CDFs for Monte Carlo
alone, and the tuner's convergence."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .file import Study  # noqa: E402
from .results import read_table  # noqa: E402


def _safe(name: str) -> str:
    return name.replace(".", "_")


def _complete(table) -> np.ndarray:
    return np.array([s == "complete" for s in table["status"]], dtype=bool)


def plot_study(study: Study, table_path: Path, out_dir: Path,
               nominal: dict[str, float], note: str = "") -> list[Path]:
    """The plots that fit the study's shape; returns the files written. ``nominal``: the
    parameters' nominal values (the base of the grid's factor axes); ``note`` goes into
    every title (an unfinished study says so)."""
    title = f"{study.name} ({note})" if note else study.name
    table = read_table(table_path)
    if not table:
        return []
    ok = _complete(table)
    axes = study.axis_values(nominal)
    written = []
    for metric in study.plot_metrics:
        values = np.where(ok, table[metric], np.nan)
        if len(axes) == 2:
            written.append(_heat_map(study, axes, table, values, metric, title, out_dir))
        elif len(axes) == 1:
            written.append(_line(study, axes, table, values, metric, title, out_dir))
        else:
            written.append(_distribution(values, metric, title, out_dir))
    return written


def _grid_statistic(table, values, names, points) -> np.ndarray:
    # The median over the Monte Carlo samples of each grid point (the value itself without).
    out = np.full(tuple(len(p) for p in points), np.nan)
    for index in np.ndindex(*out.shape):
        mask = np.ones(len(values), dtype=bool)
        for axis, i in enumerate(index):
            mask &= np.isclose(table[names[axis]], float(points[axis][i]))
        selected = values[mask]
        selected = selected[np.isfinite(selected)]
        if len(selected):
            out[index] = np.median(selected)
    return out


def _heat_map(study: Study, axes, table, values, metric: str, title: str,
              out_dir: Path) -> Path:
    (x_name, x_values), (y_name, y_values) = axes
    grid = _grid_statistic(table, values, [x_name, y_name], [x_values, y_values])
    fig, ax = plt.subplots(figsize=(6.5, 5), constrained_layout=True)
    image = ax.imshow(grid.T, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(x_values)), [f"{v:.3g}" for v in x_values])
    ax.set_yticks(range(len(y_values)), [f"{v:.3g}" for v in y_values])
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    for (i, j), v in np.ndenumerate(grid):
        if np.isfinite(v):
            ax.text(i, j, f"{v:.3g}", ha="center", va="center", color="w", fontsize=7)
    fig.colorbar(image, label=metric + (" (median over samples)" if study.distributions else ""))
    ax.set_title(f"{title}: {metric}")
    path = out_dir / f"heatmap_{_safe(metric)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _line(study: Study, axes, table, values, metric: str, title: str, out_dir: Path) -> Path:
    (name, points), = axes
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    x = np.array([float(p) for p in points])
    median, low, high = [], [], []
    for p in points:
        sel = values[np.isclose(table[name], float(p))]
        sel = sel[np.isfinite(sel)]
        median.append(np.median(sel) if len(sel) else np.nan)
        low.append(np.percentile(sel, 5) if len(sel) else np.nan)
        high.append(np.percentile(sel, 95) if len(sel) else np.nan)
    ax.plot(x, median, "o-", label="median" if study.distributions else metric)
    if study.distributions:
        ax.fill_between(x, low, high, alpha=0.3, label="5-95 %")
        ax.legend()
    ax.set_xlabel(name)
    ax.set_ylabel(metric)
    ax.set_title(f"{title}: {metric}")
    ax.grid(True, alpha=0.3)
    path = out_dir / f"line_{_safe(metric)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _distribution(values, metric: str, title: str, out_dir: Path) -> Path:
    finite = np.sort(values[np.isfinite(values)])
    fig, (hist, cdf) = plt.subplots(1, 2, figsize=(9, 3.8), constrained_layout=True)
    if len(finite):
        hist.hist(finite, bins=min(30, max(5, len(finite) // 5)))
        cdf.step(finite, np.arange(1, len(finite) + 1) / len(finite), where="post")
    hist.set_xlabel(metric)
    hist.set_ylabel("runs")
    cdf.set_xlabel(metric)
    cdf.set_ylabel("empirical CDF")
    cdf.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: {metric} over {len(finite)} runs")
    path = out_dir / f"distribution_{_safe(metric)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_convergence(objective: np.ndarray, out_dir: Path, title: str) -> Path:
    """Every evaluation's objective and the best so far."""
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    finite = np.where(np.isfinite(objective), objective, np.nan)
    ax.plot(finite, ".", alpha=0.5, label="evaluation")
    ax.plot(np.fmin.accumulate(np.where(np.isfinite(finite), finite, np.inf)), "-", label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("objective")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, alpha=0.3)
    path = out_dir / "convergence.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
