"""Studies run by several controllers (``controllers = [...]`` in the file), margin studies
(``[margins]``), and several such studies in one go (``python -m cosim margins``).

Order of work, so that a mistake in any file costs no run:

1. every (study, controller) part is planned and checked: names against that controller's
   FMUs (a parameter the chosen FMU lacks is refused here), the sample times, the nominal
   point on every margin axis;
2. the noise is calibrated once per scenario, on the system's own controller, so every
   controller of a study meets the same noise (as in ``compare``);
3. one engine per controller runs every run of every part it has (the FMUs go to the
   workers once); each outcome goes to its part's ``runs.csv`` as it arrives;
4. each part's summary; for margin studies the margins and the region plots.

Output: ``<out>/<controller>/`` per part (``runs.csv``, ``study.json``, summaries), and for a
margin study ``margins.md``, ``margins.csv`` and ``region.png`` in ``<out>``; with several
studies each has ``<out>/<study name>/`` and the combined ``margins.md``/``.csv`` are in
``<out>``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from cosim.scenarios.controllers import controller_scenario
from cosim.exceptions import StudyInterrupted
from cosim.master.system import load_system

from .engine import make_engine
from .file import Study
from .margins import IncompleteSweep, Margin, check_axes_hold_nominal, grid_margins
from .margin_part import Part
from .margin_report import write_margins
from .plan import check_runs
from .results import check_table_free, read_table
from .study import (INTERRUPTED, OpenStudy, RunBar, calibrate_noise, finish_study,
                    open_study, prepare)


def plan_parts(studies: list[Study], out: Path, args: argparse.Namespace,
               nested: bool) -> list[Part]:
    """Every part, checked; then the noise calibrated once per scenario."""
    parts = []
    for study in studies:
        study_dir = out / study.name if nested else out
        for controller in study.controllers or (study.controller or "",):
            if study.controllers:
                scenario, fmu = controller_scenario(study.scenario, controller, study.gains)
            else:
                scenario, fmu = study.scenario, study.controller
            prepared = prepare(scenario, study.parameter_names, study.plot_metrics, study.source,
                               args.system, args.fmu_dir, controller=fmu,
                               noise_scenario=study.scenario, calibrate=False)
            label = controller or (Path(fmu).stem if fmu else prepared.spec.controller)
            study.check_nominal(prepared.nominal)
            judged_from = None
            if study.margins is not None:
                check_axes_hold_nominal(study.source, study.axis_values(prepared.nominal),
                                        prepared.nominal)
                judged_from = scenario.metrics.steady_state_from
            check_runs(scenario, prepared.targets, study.runs(prepared.nominal), study.source,
                       judged_from, models=not study.distributions)
            parts.append(Part(study, label, prepared, study_dir / label))
    for part in parts:  # before any file is written, as every other check
        check_table_free(part.out_dir / "runs.csv", args.resume)
    base = load_system(args.system)
    calibrations: dict[str, tuple[float, float] | None] = {}
    for part in parts:
        key = repr(part.study.scenario)
        if key not in calibrations:
            calibrations[key] = calibrate_noise(part.study.scenario, base, args.fmu_dir)
        part.prepared = replace(part.prepared, calm_rms=calibrations[key])
    return parts


def run_studies(studies: list[Study], out: Path, args: argparse.Namespace, nested: bool) -> int:
    """Run (or resume) every part of ``studies``; write the margins; the exit status."""
    parts = plan_parts(studies, out, args, nested)
    opened = [open_study(p.study, p.prepared, p.out_dir, args.resume) for p in parts]
    planned = sum(len(o.planned) for o in opened)
    missing = sum(len(o.missing) for o in opened)
    print(f"{', '.join(s.name for s in studies)}: {len(parts)} parts (study x controller), "
          f"{planned} runs, {planned - missing} already done, {missing} to run -> {out}")
    status, reason, ran, elapsed, workers = _run_all(opened, args, planned - missing)
    if ran:
        print(f"{ran} runs in {elapsed:.1f} s: {ran / elapsed:.2f} runs/s on {workers} workers")
    for o in opened:
        finish_study(o, plots=not args.no_plots, interrupted=reason)
    margin_studies = [s for s in studies if s.margins is not None]
    if margin_studies:
        margins = {s.name: study_margins(s, [p for p in parts if p.study is s])
                   for s in margin_studies}
        # After Ctrl-C, no region plots either (finish_study: within a second of it)
        text = write_margins(margin_studies, parts, margins, out, nested,
                             plots=not args.no_plots and reason != INTERRUPTED)
        print(text)
    return status


def _run_all(opened: list[OpenStudy], args: argparse.Namespace,
             already: int) -> tuple[int, str | None, int, float, int]:
    """Run the missing runs, through one engine for every set of FMUs: (status, why it
    stopped early or None, runs, s, workers)."""
    groups: dict[tuple, list[OpenStudy]] = {}
    for o in opened:
        spec, blobs = o.prepared.payload
        groups.setdefault((str(spec.source), tuple(b.digest for b in blobs)), []).append(o)
    bar = RunBar("runs", sum(len(o.planned) for o in opened), already, not args.no_progress)
    ran, workers, status, reason = 0, 0, 0, None
    start = time.perf_counter()
    # Ids shifted past the previous parts', to share one engine; each set of FMUs' runs
    # together, so that a worker rebuilds its instances about once per set.
    members = [o for group in groups.values() for o in group]
    system_of = {id(o): k for k, group in enumerate(groups.values()) for o in group}
    offsets, tasks, offset = [], [], 0
    for o in members:
        offsets.append(offset)
        tasks += [replace(t, system=system_of[id(o)]) for t in o.tasks(offset)]
        offset += len(o.planned)
    try:
        if tasks:
            first, *more = [group[0].prepared.payload for group in groups.values()]
            with make_engine(first, args.workers, args.dask, more) as engine:
                workers = engine.workers
                for outcome in engine.run(tasks):
                    index = max(i for i, off in enumerate(offsets) if off <= outcome.run_id)
                    outcome.run_id -= offsets[index]
                    members[index].table.add(outcome)
                    bar.done(outcome)
                    ran += 1
    except StudyInterrupted as exc:
        status = 1
        reason = str(exc)
    except KeyboardInterrupt:
        status = 130
        reason = INTERRUPTED
    except BaseException:
        for o in opened:
            o.table.close()
        raise
    finally:
        bar.close()
    if status:
        print(f"error: {reason}; what finished is in each part's runs.csv: run again with "
              f"--resume for the rest", file=sys.stderr)
    return status, reason, ran, time.perf_counter() - start, workers


def study_margins(study: Study, parts: list[Part]) -> dict[str, list[Margin]]:
    """Per controller, the margin of each axis of ``study`` (from the runs on disk)."""
    out = {}
    for part in parts:
        table = read_table(part.out_dir / "runs.csv")
        names = part.study.parameter_names
        rows = []
        for i, status in enumerate(table.get("status", [])):
            metrics = {k: float(v[i]) for k, v in table.items() if k not in ("status", "error")}
            rows.append(({n: metrics[n] for n in names}, study.margins.passes(status, metrics)))
        axes = study.axis_values(part.prepared.nominal)
        try:
            out[part.controller] = grid_margins(axes, part.prepared.nominal, rows)
        except IncompleteSweep:  # an interrupted study: no margin to read yet
            out[part.controller] = []
    return out
