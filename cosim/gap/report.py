"""The gap study's files: ``gap.md`` (the tables: each term alone and the combinations beside
the paper's hardware figures and the twin's), ``gap.json`` (every number), ``closest.toml``
(the closest combination as a parameter set that :func:`fmu_src.parameters.load_parameter_set`
reads), and the short table printed at the end."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cosim.master.results_file import replace_atomically
from fmu_src.parameters import INTEGER_PARAMETERS

from .figures import ANGLE_FIGURES, AXES, FIGURE_NAMES, MOTORS
from .paper import CASES, Target, log_ratio
from .result import GapResult, Row
from .terms import plant_values

COMMAND = "python -m cosim gap"
ANGLE_HEADINGS = {"steady_4s": "steady ≥ 4 s", "steady": "steady ≥ {steady:g} s",
                  "max_error": "max \\|e\\|", "settling": "settling 0.1 rad (s)"}
SOURCE_TITLES = {"encoder": "on the encoder angle (what the paper measured)",
                 "true": "on the true angle"}


def _number(name: str, value: float, duration: float) -> str:
    if math.isnan(value):
        return "nan"
    kind = name.split(".")[-1]
    if kind == "settling":
        return "never" if value >= duration else f"{value:.3g}"
    if kind == "peak":
        return f"{value:.1f}"
    if kind == "saturated":
        return f"{100 * value:.2g} %"
    return f"{value:.3g}"


def _cell(row: Row, case: str, names: list[str], duration: float) -> str:
    parts = []
    for name in names:
        change = row.changes.get(case, {}).get(name, 0.0)
        if row.kind == "term" and change is None:
            parts.append("=")
        else:
            parts.append(_number(name, row.figures[case].mean[name], duration))
    return " / ".join(parts)


def _target(targets: dict[str, Target], case: str, name: str) -> Target | None:
    """The paper's figure for ``name`` (a motor's peak: the paper's one peak, V.peak)."""
    return targets.get(f"{case}:{name}") or (targets.get(f"{case}:V.peak")
                                              if name.endswith(".peak") else None)


def _paper_cell(targets: dict[str, Target], case: str, names: list[str], simulation: bool) -> str:
    found = [_target(targets, case, name) for name in names]
    if simulation:
        parts = [t.simulation if t and t.simulation else "–" for t in found]
    else:
        parts = [("≤ " if t.kind == "at_most" else "") + f"{t.value:g}" if t else "–" for t in found]
    if names[0].endswith(".peak"):  # the paper gives one peak for both motors
        return parts[0] if parts[0] == "–" else f"{parts[0]} (the larger)"
    shown = not simulation and any(t and not t.weight for t in found)
    return " / ".join(parts) + (" (shown only)" if shown else "")


def _columns(source: str) -> list[tuple[str, list[str]]]:
    columns = [(figure, [f"{source}.{axis}.{figure}" for axis in AXES]) for figure in ANGLE_FIGURES]
    if source == "encoder":
        columns += [("peak", [f"{m}.peak" for m in MOTORS]),
                    ("saturated", [f"{m}.saturated" for m in MOTORS])]
    return columns


def _rows(result: GapResult) -> list[Row]:
    terms = [result.ends[t.name][result.nearer[t.name]] for t in result.spec.terms]
    return [result.twin, *terms, result.all_at_ends, result.closest]


def figure_table(result: GapResult, case: str, source: str) -> list[str]:
    """One case's table on one source: the paper's rows, the twin, each term at its nearer
    end ('=' where it changes nothing we can tell), the combinations."""
    scenario = result.plan.cases[case].scenario
    steady = scenario.metrics.steady_state_from
    columns = _columns(source)
    headings = [ANGLE_HEADINGS.get(f, f).format(steady=steady) + " θ / ψ" for f, _ in columns
                if f in ANGLE_FIGURES]
    if source == "encoder":
        headings += ["peak \\|V\\| p / y (V)", "saturated p / y", "distance"]
    lines = [f"| {case} | " + " | ".join(headings) + " |",
             "|---|" + "---|" * len(headings)]
    targets = {t.key: t for t in result.targets}
    measured = "" if source == "encoder" else " (its encoders)"
    for label, simulation in (("paper, hardware", False), ("paper, simulation", True)):
        cells = [_paper_cell(targets, case, [n.replace("true.", "encoder.", 1) for n in names],
                             simulation) for _, names in columns]
        label += measured
        lines.append(f"| {label} | " + " | ".join(cells) + (" | |" if source == "encoder" else " |"))
    for row in _rows(result):
        cells = [_cell(row, case, names, scenario.duration) for _, names in columns]
        if source == "encoder":
            cells.append(f"{row.distance:.3f}")
        lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
    return lines


def closeness(result: GapResult, row: Row) -> list[dict[str, Any]]:
    """Per weighted (and shown) target: the paper's figure, the twin's, the row's and the
    row's factor from the paper (exp of its log ratio; 1 for a bound that holds)."""
    out = []
    for t in result.targets:
        floor = result.floors[t.case][t.figure]
        value = row.figures[t.case].mean[t.figure]
        out.append({"case": t.case, "figure": t.figure, "paper": t.value, "kind": t.kind,
                    "weight": t.weight, "twin": result.twin.figures[t.case].mean[t.figure],
                    "value": value, "factor": math.exp(log_ratio(t, value, floor))})
    return out


def _closeness_table(result: GapResult) -> list[str]:
    lines = ["| case | figure | paper (hardware) | twin | all at their nearer ends | closest | closest / paper |",
             "|---|---|---|---|---|---|---|"]
    for entry, other in zip(closeness(result, result.closest), closeness(result, result.all_at_ends)):
        duration = result.plan.cases[entry["case"]].scenario.duration
        paper = ("≤ " if entry["kind"] == "at_most" else "") + f"{entry['paper']:g}"
        shown = "" if entry["weight"] else " (shown only)"
        lines.append(f"| {entry['case']} | {entry['figure']}{shown} | {paper} | "
                     f"{_number(entry['figure'], entry['twin'], duration)} | "
                     f"{_number(entry['figure'], other['value'], duration)} | "
                     f"{_number(entry['figure'], entry['value'], duration)} | "
                     f"{entry['factor']:.2f} |")
    return lines


def _terms_table(result: GapResult) -> list[str]:
    weighted = [t for t in result.targets if t.weight > 0]
    lines = ["| term | range | distance at low / high | moves (weighted figures, at either end) | range from |",
             "|---|---|---|---|---|"]
    for term in result.spec.terms:
        ends = result.ends[term.name]
        moved = sorted({f"{w.case[:5]} {w.figure}" for w in weighted for e in ends.values()
                        if e.changes[w.case][w.figure] is not None})
        low, high = term.describe(term.low), term.describe(term.high)
        distances = " / ".join((f"**{ends[e].distance:.3f}**" if result.nearer[term.name] == e
                                else f"{ends[e].distance:.3f}") for e in ("low", "high"))
        lines.append(f"| {term.name} ({', '.join(term.parameters)}) | {low} .. {high} | "
                     f"{distances} | {', '.join(moved) or 'none'} | {term.source} |")
    return lines


def _voltage_verdict(result: GapResult, row: Row) -> str:
    u, d = row.figures["undisturbed"].mean, row.figures["disturbed"].mean
    saturated = max(u["Vp.saturated"], u["Vy.saturated"], d["Vp.saturated"], d["Vy.saturated"])
    return (f"peak |V| {u['V.peak']:.1f} V undisturbed (the hardware's peaks: 10.2 V) and "
            f"{d['V.peak']:.1f} V disturbed (the hardware's: within 15 V); at the ±24 V limit "
            f"for {100 * saturated:.2g} % of a run at most")


def write_markdown(result: GapResult, path: Path) -> None:
    """gap.md."""
    spec, closest = result.spec, result.closest
    values = _point(result, closest.point) or "the twin"
    search = result.search
    lines = [
        "# The gap between the twin and the paper's hardware",
        "",
        f"`{COMMAND}` ({result.runs} runs; terms {spec.source.name}, {spec.phases} encoder "
        f"phases per configuration; IPBSMC with its shipped tuned gains on "
        f"{spec.undisturbed.name} and {spec.disturbed.name}, {spec.undisturbed.duration:g} s, "
        f"the noise calibrated once on the twin). Method and reading: docs/gap.md.",
        "",
        "## The closest combination",
        "",
        f"Distance to the paper's hardware figures (weighted RMS of ln(figure / paper) on the "
        f"encoder angles, one-sided for its bounds; exp(distance) is a typical factor): twin "
        f"{result.twin.distance:.3f} (x{math.exp(result.twin.distance):.2f}), every term at "
        f"its nearer end {result.all_at_ends.distance:.3f} "
        f"(x{math.exp(result.all_at_ends.distance):.2f}), closest {closest.distance:.3f} "
        f"(x{math.exp(closest.distance):.2f}).",
        "",
        f"Closest: {values}.",
        f"It needs {_voltage_verdict(result, closest)}.",
        "",
    ]
    if search is not None:
        lines += [f"Optimiser: differential evolution over {len(result.searched)} terms "
                  f"({', '.join(t.name for t in result.searched)}: those that move a weighted "
                  f"figure at either end), {len(search.distances)} evaluations of one phase, "
                  f"population {spec.population}, seed {spec.seed}; the best by generation "
                  + ", ".join(f"{d:.3f}" for d in search.best_by_generation())
                  + f"; the closest at {spec.phases} phases {closest.distance:.3f}.", ""]
    else:
        lines += ["No term moves a figure the distance weighs: nothing to optimise.", ""]
    lines += _closeness_table(result) + [""]
    for case in CASES:
        for source in ("encoder", "true"):
            lines += [f"## {case.capitalize()}, {SOURCE_TITLES[source]}", ""]
            lines += figure_table(result, case, source) + [""]
    lines += ["Each term alone at the end of its range nearer the paper's figures; `=`: no "
              "change from the twin we can tell (within one count, one step, or the spread "
              "of its encoder phases). Settling `never`: outside 0.1 rad at the end.", "",
              "## Each term at both ends", ""]
    lines += _terms_table(result) + [""]
    _write(path, "\n".join(lines))


def _point(result: GapResult, point: dict[str, float]) -> str:
    """A configuration's term values as a table shows them (``K_sp x3.41, tau_rotor 0.21``)."""
    terms = {t.name: t for t in result.spec.terms}
    return ", ".join(f"{name} {terms[name].describe(x)}" for name, x in point.items())


def _row_json(row: Row) -> dict[str, Any]:
    return {"label": row.label, "kind": row.kind, "point": row.point, "distance": row.distance,
            "figures": {case: {"mean": f.mean, "low": f.low, "high": f.high, "runs": f.runs}
                        for case, f in row.figures.items()},
            "changes": row.changes}


def write_json(result: GapResult, path: Path) -> None:
    """gap.json: every configuration's figures, the targets, the search."""
    search = result.search
    data = {
        "terms": {t.name: {"parameters": list(t.parameters), "low": t.low, "high": t.high,
                           "relative": t.relative, "source": t.source,
                           "nearer_end": result.nearer[t.name]} for t in result.spec.terms},
        "targets": [t.__dict__ for t in result.targets],
        "figures": list(FIGURE_NAMES),
        "floors": result.floors,
        "noise_base_V": result.plan.cases["disturbed"].calm_rms,
        "twin": _row_json(result.twin),
        "ends": {name: {end: _row_json(row) for end, row in ends.items()}
                 for name, ends in result.ends.items()},
        "all_at_ends": _row_json(result.all_at_ends),
        "closest": {**_row_json(result.closest), "closeness": closeness(result, result.closest)},
        "search": None if search is None else {
            "terms": [t.name for t in result.searched], "evaluations": len(search.distances),
            "best_by_generation": search.best_by_generation(), "message": search.message,
            "population": result.spec.population, "maxiter": result.spec.maxiter,
            "seed": result.spec.seed},
        "runs": result.runs,
    }
    _write(path, json.dumps(data, indent=2) + "\n")


def write_parameter_set(result: GapResult, path: Path) -> None:
    """closest.toml: the twin's plant with the closest combination's values."""
    twin = result.plan.cases["undisturbed"].scenario
    values = plant_values(result.spec, result.closest.point, twin.plant_start_values())
    params = twin.plant_parameters().with_values(**values)
    lines = [f"# The plant of the gap study's closest combination to the paper's hardware "
             f"figures ({COMMAND}):",
             f"# the twin ({twin.plant_set}) with "
             + (_point(result, result.closest.point) or "nothing changed")
             + f"; distance {result.closest.distance:.4g} (twin {result.twin.distance:.4g}).",
             f'description = "{twin.plant_set} with the gap study\'s closest combination"', ""]
    for name, value in params.as_dict().items():
        lines.append(f"{name} = {int(value) if name in INTEGER_PARAMETERS else float(value)!r}")
    _write(path, "\n".join(lines) + "\n")


def print_table(result: GapResult) -> None:
    """The short table: encoder steady errors from 4 s and peak |V| per case, the distance."""
    head = (f"{'configuration':<34} {'undisturbed θ/ψ (rad)':>22} {'V':>5} "
            f"{'disturbed θ/ψ (rad)':>20} {'V':>5} {'dist':>6}")
    targets = {t.key: t for t in result.targets}
    print(head)
    print("-" * len(head))
    cells = []
    for case in CASES:
        steady = [_target(targets, case, f"encoder.{axis}.steady_4s") for axis in AXES]
        peak = _target(targets, case, "V.peak")
        cells.append(" / ".join(f"{t.value:g}" if t else "-" for t in steady))
        cells.append(("<=" if peak and peak.kind == "at_most" else "")
                     + (f"{peak.value:g}" if peak else "-"))
    print(f"{'paper, hardware':<34} {cells[0]:>22} {cells[1]:>5} {cells[2]:>20} {cells[3]:>5}")
    for row in _rows(result):
        cells = []
        for case in CASES:
            m = row.figures[case].mean
            cells.append(f"{m['encoder.theta.steady_4s']:.3f} / {m['encoder.psi.steady_4s']:.3f}")
            cells.append(f"{m['V.peak']:.1f}")
        print(f"{row.label[:34]:<34} {cells[0]:>22} {cells[1]:>5} {cells[2]:>20} {cells[3]:>5} "
              f"{row.distance:>6.3f}")


def _write(path: Path, text: str) -> None:
    """``path`` whole or not at all (a private name, then renamed)."""
    replace_atomically(path, lambda handle: handle.write(text))


def write_report(result: GapResult, out: Path) -> None:
    """Every file, then the printed table."""
    write_markdown(result, out / "gap.md")
    write_json(result, out / "gap.json")
    write_parameter_set(result, out / "closest.toml")
    print_table(result)
    print(f"-> {out / 'gap.md'}, closest combination: {out / 'closest.toml'}")
