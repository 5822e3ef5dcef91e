"""What the claims study writes: ``claims.json`` (one object per claim), ``claims.md`` (the
table, the excitation of each claim's term, how it was judged), ``power.json`` and
``power.md`` (which weakened controllers each scenario detects). Markdown cells escape ``|``
so that every renderer shows the tables."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .excitation import TERM_NAMES
from .figures import FIGURES, shown, untransform
from .power import PowerCell, PowerScenario, cell_summary
from .verdicts import Verdict
from .weakenings import Change


def _md(text: str) -> str:
    return str(text).replace("|", "\\|")


def _number(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.3g}"


def write_claims(verdicts: list[Verdict], excitation: dict[str, dict[str, Any]], out: Path,
                 budget: dict[str, Any]) -> None:
    """claims.json and claims.md."""
    objects = [{**v.as_json(), "excitation": excitation.get(v.claim.id)} for v in verdicts]
    _write(out / "claims.json", json.dumps({"budget": budget, "claims": objects}, indent=2) + "\n")
    lines = ["# The paper's claims on the Aero 2", "",
             f"`python -m cosim claims`: {budget['seeds']} noise seeds, {budget['tunings']} "
             f"tunings per controller, every claim one Holm family (95 %). Effect: the claimed "
             f"design's benefit (the ablation's or rival's figure minus the claimed design's; "
             f"the bound minus it), interval at the claim's Holm level, for every pairing of "
             f"tunings (claims.json has each).", "",
             "| claim | scenario | against | figure | claimed / against | effect [interval] | floor | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for v in verdicts:
        fig, d = v.claim.figure, v.decision
        effect = (f"{shown(fig, d.mean):+.3g} [{shown(fig, d.low):+.3g}, "
                  f"{shown(fig, d.high):+.3g}] {fig.unit}")
        means = f"{_figure_value(fig, v.claimed_mean)} / {_figure_value(fig, v.other_mean)}"
        lines.append("| " + " | ".join(_md(x) for x in (
            v.claim.claim, v.claim.scenario, v.claim.against, fig.label, means, effect,
            f"{shown(fig, v.floor):.3g} {fig.unit}", f"**{v.verdict}**")) + " |")
    lines += ["", "## Why", ""]
    lines += [f"- **{_md(v.claim.id)}** ({v.verdict}): {_md(v.reason)}." for v in verdicts]
    excited = {cid: e for cid, e in excitation.items() if e}
    if excited:
        lines += ["", "## What each scenario excites", "",
                  "RMS over the claimed design's first run (N*m, pitch / yaw), and the share of "
                  "steps with s outside the boundary layer.", "",
                  "| claim | run | " + " | ".join(TERM_NAMES.values()) + " | total torque | "
                  "s outside the layer |", "|---|---|" + "---|" * (len(TERM_NAMES) + 2)]
        for cid, e in excited.items():
            rms = e["rms_torque_Nm"]
            cells = [" / ".join(_number(x) for x in rms[t]) for t in TERM_NAMES]
            lines.append("| " + " | ".join(_md(x) for x in (
                cid, e["scenario"], *cells, " / ".join(_number(x) for x in e["rms_total_torque_Nm"]),
                " / ".join(f"{100 * x:.3g} %" for x in e["outside_layer_share"]))) + " |")
    _write(out / "claims.md", "\n".join(lines) + "\n")


def write_power(cells: list[PowerCell], bounds: dict[str, dict[str, Any]],
                scenarios: list[PowerScenario], weakenings: dict[str, Change], out: Path) -> None:
    """power.json and power.md: per weakening, the default study's bounds and each
    scenario's figures."""
    by = {(c.weakening, c.scenario): c for c in cells}
    rows = []
    for name, change in weakenings.items():
        rows.append({"weakening": name, "description": change.description,
                     "default_study_bounds": bounds[name],
                     "figures": {s.name: {"detected": by[(name, s.name)].detected,
                                          "by": by[(name, s.name)].by,
                                          "effects": {f: {"effect": shown(FIGURES[f], d.mean),
                                                          "ci_low": shown(FIGURES[f], d.low),
                                                          "ci_high": shown(FIGURES[f], d.high),
                                                          "outcome": d.outcome}
                                                      for f, d in by[(name, s.name)].decisions.items()}}
                                 for s in scenarios}})
    _write(out / "power.json", json.dumps({"shipped_default_study": bounds["shipped"],
                                           "weakenings": rows}, indent=2) + "\n")
    header = ["weakening", "default study: its bounds"] + [f"{Path(s.name).stem}: figures"
                                                           for s in scenarios]
    lines = ["# The study's power: which weakened controllers each scenario detects", "",
             "Default study: `python -m cosim` (seed 1) fails a bound the shipped controller "
             "meets. Figures: a figure of the scenario worse than the shipped controller's by "
             "more than its floor, run by run over the seeds (Holm over the table).", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row, (name, change) in zip(rows, weakenings.items()):
        default = row["default_study_bounds"]
        bound_cell = "yes (" + "; ".join(default["failed"]) + ")" if default["detected"] else "no"
        cells = [cell_summary(by[(name, s.name)]) for s in scenarios]
        lines.append("| " + " | ".join(_md(x) for x in (f"{name}: {change.description}",
                                                         bound_cell, *cells)) + " |")
    if bounds["shipped"]["failed"]:
        lines += ["", "The shipped controller itself misses: "
                  + _md("; ".join(bounds["shipped"]["failed"])) + "."]
    _write(out / "power.md", "\n".join(lines) + "\n")


def _figure_value(fig, value: float) -> str:
    """A mean figure as a table shows it (a ratio figure's mean log back in its unit)."""
    return f"{untransform(fig, value):.3g}" if math.isfinite(value) else "n/a"


def _write(path: Path, text: str) -> None:
    """Whole or not at all: a private name, then renamed."""
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
