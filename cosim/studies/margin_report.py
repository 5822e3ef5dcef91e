"""The margin table of one or several margin studies: per swept parameter and controller,
the range it tolerates around the nominal value (:mod:`cosim.studies.margins`), as
``margins.md`` (the table the command prints) and ``margins.csv``; and the region plots."""
from __future__ import annotations

import csv
from pathlib import Path

from .file import Study
from .margin_part import Part
from .margins import Margin, format_range


CSV_COLUMNS = ("study", "parameter", "scales", "relative", "nominal", "controller",
               "passes_at_nominal", "low", "high", "low_at_edge", "high_at_edge")


def _label(study: Study, name: str) -> str:
    scaled = study.factor_axes.get(name, ())
    with_ = f" (with {', '.join(s.split('.', 1)[1] for s in scaled)})" if scaled else ""
    unit = " (x nominal)" if name in study.factor_axes else ""
    return f"{name}{with_}{unit}"


def format_margins(studies: list[Study], controllers: list[str],
                   margins: dict[str, dict[str, list[Margin]]]) -> str:
    """A Markdown table: one row per swept parameter, one column per controller."""
    header = ["study", "parameter", "nominal", *controllers]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for study in studies:
        by_controller = margins[study.name]
        for axis, (name, _) in enumerate(study.grid):
            cells = []
            nominals = set()
            for controller in controllers:
                found = by_controller.get(controller)
                if not found:
                    cells.append("-" if controller not in by_controller else "incomplete")
                    continue
                nominals.add(found[axis].nominal)
                cells.append(format_range(found[axis], name in study.factor_axes))
            nominal = (f"{nominals.pop():.4g}" if len(nominals) == 1
                       else "per controller" if nominals else "-")
            lines.append("| " + " | ".join([study.name, _label(study, name), nominal, *cells]) + " |")
    by_bound: dict[tuple[float, float, float], list[str]] = {}
    for s in studies:
        m = s.margins
        by_bound.setdefault((m.bound, m.max_saturated_fraction, m.max_oscillation),
                            []).append(s.name)
    bounds = "; ".join(f"{', '.join(names)}: steady |e| <= {bound:g} rad on both true angles, "
                       f"no sustained oscillation above {oscillation:g} rad, at the voltage "
                       f"limit at most {saturated:.0%} of the steady window"
                       for (bound, saturated, oscillation), names in by_bound.items())
    return ("\n".join(lines) + "\n\nEach cell: the range of the swept value around its nominal "
            "one (the other swept parameter at its nominal value) over which the controller "
            f"meets the bounds ({bounds}); ≤ / ≥: the end of the sweep, so the margin is at "
            "least that wide. The controllers' models keep their nominal values: a swept plant "
            "parameter is a mismatch.")


def write_margins(studies: list[Study], parts: list[Part],
                  margins: dict[str, dict[str, list[Margin]]], out: Path, nested: bool,
                  plots: bool) -> str:
    """Write margins.md/.csv (per study, and combined in ``out`` when ``nested``) and the
    region plots; return the combined table."""
    from .margin_plots import plot_region

    controllers = list(dict.fromkeys(p.controller for p in parts))
    for study in studies:
        study_dir = out / study.name if nested else out
        study_parts = [p for p in parts if p.study is study]
        if nested:
            _write(study_dir, [study], [p.controller for p in study_parts], margins)
        if plots:
            plot_region(study, study_parts, study_dir / "region.png")
    return _write(out, studies, controllers, margins)


def _write(folder: Path, studies: list[Study], controllers: list[str],
           margins: dict[str, dict[str, list[Margin]]]) -> str:
    text = format_margins(studies, controllers, margins)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "margins.md").write_text(text + "\n", encoding="utf-8")
    with (folder / "margins.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for study in studies:
            for controller, found in margins[study.name].items():
                for (name, _), m in zip(study.grid, found):
                    writer.writerow([study.name, name, " ".join(study.factor_axes.get(name, ())),
                                     name in study.factor_axes, repr(m.nominal), controller,
                                     m.low is not None, "" if m.low is None else repr(m.low),
                                     "" if m.high is None else repr(m.high),
                                     m.low_at_edge, m.high_at_edge])
    return text
