"""``python -m cosim study FILE``: run a study's runs over the FMUs in parallel, write each
run as it finishes, then the summary and the plots. The same engine serves the tuner.

Order of work: everything that can be wrong with the study file is checked (names against
the FMUs' model descriptions) before the first run; the noise level is calibrated once on
the nominal scenario with the system's own controller; the runs go to the engine; each outcome is appended to ``runs.csv``
and pushed to disk the moment it arrives.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from cosim.exceptions import ConfigError, FMUError, StudyInterrupted
from cosim.fmus.lookup import model_identifier, resolve_fmu
from cosim.hil.device import declares_device
from cosim.master.recording import VoltageScale
from cosim.master.runner import run_scenario
from cosim.master.system import SystemSpec, load_system
from cosim.scenarios.scenario import Scenario

from .engine import Engine, make_engine
from .file import Study
from .plan import (Target, check_names, check_runs, check_scenario_values, nominal_values,
                   scenario_for_run)
from .results import ResultsTable, summarize_table, write_summary
from .worker import FMUBlob, RunOutcome, RunTask



@dataclass
class Prepared:
    """What every run of a study or a tuning shares."""

    scenario: Scenario
    spec: SystemSpec
    targets: dict[str, Target]
    nominal: dict[str, float]
    calm_rms: tuple[float, float] | None
    payload: tuple[SystemSpec, tuple[FMUBlob, ...]]

    def fingerprint(self) -> str:
        """What a resumed study must share with the one on disk: the scenario, the system
        and the FMUs (by content)."""
        text = repr((self.scenario, str(self.spec.source), self.spec.components,
                     [b.digest for b in self.payload[1]]))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def task(self, run_id: int, values: dict[str, Any]) -> RunTask:
        """The task of one run."""
        scenario, std = scenario_for_run(self.scenario, self.targets, values, self.calm_rms)
        return RunTask(run_id, values, scenario, std, scenario.algorithm)


def prepare(scenario: Scenario, names: list[str], plot_metrics: tuple[str, ...], source: Path,
            system: Path, fmu_dir: Path, controller: str | None = None,
            noise_scenario: Scenario | None = None, calibrate: bool = True) -> Prepared:
    """Check the names, find the nominal values, calibrate the noise, read the FMUs.

    ``controller`` (a project FMU name or a .fmu path) replaces the system's controller.
    ``noise_scenario`` is the scenario whose undisturbed run with the system's own
    controller sets the noise level (default: ``scenario``); comparisons pass the same one
    for every controller and every gains file. ``calibrate`` False leaves ``calm_rms``
    None, for a caller that checks several studies before it runs anything and calibrates
    once (:func:`calibrate_noise`).
    """
    base = load_system(system)
    spec = load_system(system)
    if controller:
        spec.replace_fmu("controller", controller)
    paths = {name: resolve_fmu(ref, fmu_dir) for name, ref in spec.components.items()}
    if declares_device(paths[spec.plant]):
        raise ConfigError(f"{spec.source}: the plant {spec.plant} is a device in the loop: "
                          f"studies run many co-simulations in parallel, on simulated plants only")
    check_scenario_values(scenario, spec, paths)
    targets = check_names(names, plot_metrics, spec, paths, source, scenario)
    nominal = nominal_values(scenario, targets)
    calm_rms = calibrate_noise(noise_scenario or scenario, base, fmu_dir) if calibrate else None
    blobs = tuple(FMUBlob.read(name, path) for name, path in paths.items())
    return Prepared(scenario, spec, targets, nominal, calm_rms, (spec, blobs))


def calibrate_noise(scenario: Scenario, base: SystemSpec, fmu_dir: Path) -> tuple[float, float] | None:
    """The voltage statistics (V; RMS or peak/3, :func:`fmu_src.noise.scale_base`) of the
    scenario run undisturbed with the system's own controller (IPBSMC): the base of the
    noise level, the same whichever controller a study runs, so
    that every controller meets the same noise. None without a disturbance to scale."""
    d = scenario.disturbance
    if not d.enabled or d.std is not None:
        return None
    own = model_identifier(base.components[base.controller], fmu_dir)
    calm = scenario.with_changes(disturbance=type(d)(enabled=False))
    if calm.controller_for != own:  # its [controller] gains are another's: the defaults
        calm = calm.with_changes(controller_values={}, controller_for=own)
    voltages = VoltageScale()
    result = run_scenario(calm, base, fmu_dir, progress=False, sinks=[voltages],
                          keep_columns=False)
    if not result.complete:
        raise FMUError(f"calibration run of the nominal scenario failed: {result.error}")
    return voltages.scale(d.relative_to)


class RunBar:
    """A progress bar of runs: done, failed, and the time left (tqdm's estimate)."""

    def __init__(self, label: str, total: int, already: int = 0, enabled: bool = True) -> None:
        from tqdm import tqdm

        self.failed = 0
        self.bar = tqdm(total=total, initial=already, desc=label, unit="run",
                        disable=not enabled, dynamic_ncols=True)

    def done(self, outcome: RunOutcome) -> None:
        self.failed += outcome.status != "complete"
        self.bar.update(1)
        self.bar.set_postfix(failed=self.failed, refresh=False)

    def close(self) -> None:
        self.bar.close()


def execute(engine: Engine, tasks: Iterable[RunTask], table: ResultsTable | None, label: str,
            total: int, already: int = 0, progress: bool = True,
            extra_of: Callable[[RunOutcome], dict[str, Any]] | None = None,
            bar: RunBar | None = None, keep: bool = True) -> list[RunOutcome]:
    """Run ``tasks``; append each outcome (with ``extra_of(outcome)`` columns) to ``table``
    as it arrives, and count it on ``bar`` (a bar of its own when None). The outcomes are
    returned, unless ``keep`` is False (a study whose outcomes are in its table: an empty
    list, so that the main process does not grow with the runs)."""
    own = bar is None
    bar = bar or RunBar(label, total, already, progress)
    outcomes = []
    try:
        for outcome in engine.run(tasks):
            if table is not None:
                table.add(outcome, extra_of(outcome) if extra_of else None)
            if keep:
                outcomes.append(outcome)
            bar.done(outcome)
    finally:
        if own:
            bar.close()
    return outcomes


@dataclass
class OpenStudy:
    """A study's output folder opened for its runs: the plan, the table (resumed or new)
    and the ids still to run."""

    study: Study
    prepared: Prepared
    out_dir: Path
    planned: dict[int, dict[str, Any]]
    table: ResultsTable
    missing: list[int]

    def tasks(self, offset: int = 0) -> list[RunTask]:
        """The missing runs' tasks, their ids shifted by ``offset`` (to share an engine)."""
        return list(self.each_task(offset))

    def each_task(self, offset: int = 0) -> Iterator[RunTask]:
        """:meth:`tasks` one at a time, each made when the engine takes it (the local pool
        takes a few at a time: a task and its scenario are released once it has run)."""
        return (self.prepared.task(offset + i, self.planned[i]) for i in self.missing)

    def report_interruption(self, reason: str) -> None:
        print(f"error: {reason}; {len(self.table.done_ids())} of {len(self.planned)} runs are in "
              f"{self.table.path}: run again with --resume for the rest", file=sys.stderr)


def open_study(study: Study, prepared: Prepared, out_dir: Path, resume: bool) -> OpenStudy:
    """Write the plan (``study.json``), open ``runs.csv`` (checked against the plan when
    resuming), and find the runs still to do."""
    planned = dict(enumerate(study.runs(prepared.nominal)))
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = {"study": str(study.source), "runs": len(planned), "parameters": study.parameter_names,
            "nominal": prepared.nominal, "noise_base_of_nominal_V": prepared.calm_rms,
            "fingerprint": prepared.fingerprint()}
    plan_path = out_dir / "study.json"
    if resume and plan_path.is_file():
        earlier = json.loads(plan_path.read_text(encoding="utf-8")).get("fingerprint")
        if earlier != plan["fingerprint"]:
            raise ConfigError(f"{plan_path}: the study on disk ran another scenario, system or "
                              f"FMUs than this one: use another --out")
    table = ResultsTable(out_dir / "runs.csv", study.parameter_names, resume=resume,
                         keep_rows=False)  # read back from the file by what comes after
    try:
        table.check_planned(planned)
        missing = [i for i in planned if i not in table.done_ids()]
        plan_path.write_text(json.dumps(plan, indent=2) + "\n", encoding="utf-8")
    except BaseException:
        table.close()
        raise
    return OpenStudy(study, prepared, out_dir, planned, table, missing)


INTERRUPTED = "interrupted"
"""Why a study stopped early when Ctrl-C or SIGTERM stopped it."""


def finish_study(opened: OpenStudy, plots: bool, interrupted: str | None = None) -> dict[str, Any]:
    """Close the table, write the summary and the plots, print the counts; the summary.

    The summary says how many runs were planned and whether the study is unfinished (and,
    when ``interrupted`` gives it, why): a summary of 4 runs is not taken for a study of 50,
    and neither are its plots, whose titles say so. After Ctrl-C or SIGTERM no plots are
    drawn: a command ends within a second of it, and drawing took two (a --resume draws
    them)."""
    opened.table.close()
    summary = summarize_table(opened.table.path)
    unfinished = summary["runs"] < len(opened.planned)
    summary = {"planned": len(opened.planned), "unfinished": unfinished,
               "interrupted": interrupted if unfinished else None, **summary}
    write_summary(summary, opened.out_dir)
    note = f"unfinished: {summary['runs']} of {len(opened.planned)} runs" if unfinished else ""
    if plots and summary["complete"] and interrupted == INTERRUPTED:
        print("plots not drawn: interrupted (a --resume draws them)")
    elif plots and summary["complete"]:
        from .plots import plot_study
        plot_study(opened.study, opened.table.path, opened.out_dir, opened.prepared.nominal,
                   note)
    print(f"{summary['complete']} complete, {summary['failed']} failed of {summary['runs']} "
          f"on disk" + (f" ({note}; --resume runs the rest)" if note else ""))
    return summary


def run_study(study: Study, out_dir: Path, args: argparse.Namespace) -> int:
    """Run (or resume) ``study`` into ``out_dir``; return the exit status. (A study with
    ``controllers`` or ``[margins]`` runs through :func:`cosim.studies.margin_run.run_studies`.)"""
    prepared = prepare(study.scenario, study.parameter_names, study.plot_metrics, study.source,
                       args.system, args.fmu_dir, controller=study.controller)
    study.check_nominal(prepared.nominal)
    check_runs(study.scenario, prepared.targets, study.runs(prepared.nominal), study.source,
               models=not study.distributions)
    opened = open_study(study, prepared, out_dir, args.resume)
    status, interrupted = 0, None
    print(f"{study.name}: {len(opened.planned)} runs, {len(opened.planned) - len(opened.missing)} "
          f"already done, {len(opened.missing)} to run -> {out_dir}")
    try:
        with make_engine(prepared.payload, args.workers, args.dask) as engine:
            execute(engine, opened.each_task(), opened.table, study.name, len(opened.planned),
                    len(opened.planned) - len(opened.missing), progress=not args.no_progress,
                    keep=False)
    except StudyInterrupted as exc:
        interrupted = str(exc)
        opened.report_interruption(interrupted)
        status = 1
    except KeyboardInterrupt:
        interrupted = INTERRUPTED
        opened.report_interruption(interrupted)
        status = 130
    except BaseException:
        opened.table.close()
        raise
    summary = finish_study(opened, plots=not args.no_plots, interrupted=interrupted)
    for metric in study.plot_metrics:
        stats = summary["metrics"].get(metric)
        if stats:
            print(f"  {metric}: median {stats['p50']:.4g} (5-95 %: {stats['p5']:.4g} .. "
                  f"{stats['p95']:.4g})")
    return status
