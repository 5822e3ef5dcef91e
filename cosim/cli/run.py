"""The ``run`` command, and the default job (``python -m cosim`` with no command): the
paper's two simulation cases as co-simulations of the FMUs, with files and a table."""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

from cosim.defaults import RESULTS as DEFAULT_OUT
from cosim.exceptions import ConfigError, RunInterrupted
from cosim.fmus.build import DEFAULT_FMU_DIR, FMUS
from cosim.fmus.lookup import model_identifier, resolve_fmu
from cosim.hil.options import HILOptions
from cosim.hil.report import format_hil_report, hil_warnings
from cosim.logs.sink import LogSink, device_description, log_path
from cosim.master.native.build import unavailable_reason
from cosim.master.native.loop import LOOPS
from cosim.master.results_file import replace_atomically
from cosim.master.runner import run_scenario
from cosim.master.system import DEFAULT_SYSTEM, load_system
from cosim.report.plot_worker import PlotWorker
from cosim.report.run_folder import RunFolder
from cosim.report.summary import RunFiles, comparison_table
from cosim.scenarios.presets import PRESETS, preset_variants
from cosim.scenarios.scenario import apply_gains, load_scenario, shipped_scenarios
from cosim.studies.plan import check_scenario_values
from cosim.studies.study import calibrate_noise

PAPER_CASES = ("undisturbed", "disturbed")


def add_common_options(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``run`` and the default job."""
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output folder (default: ./{DEFAULT_OUT})")
    parser.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR,
                        help=f"where the project's FMUs are built and found (default: ./{DEFAULT_FMU_DIR})")
    parser.add_argument("--system", type=Path, default=DEFAULT_SYSTEM,
                        help="system file: components and connections (default: the paper's loop)")
    parser.add_argument("--plant", help="plant FMU to use instead of the system's: a .fmu path, "
                                        "or 'hil' for the Aero2HIL device in the loop")
    parser.add_argument("--controller",
                        help="controller to use instead of the system's: IPBSMC, PID, LQR, SMC "
                             "or a .fmu path (the scenario's [controller] gains apply only to "
                             "the controller they are for; see --gains)")
    parser.add_argument("--preset", choices=PRESETS, default="aero2",
                        help="'paper' runs Table 1 as printed, with and without the 24 V limit")
    parser.add_argument("--step", type=float, help="communication step, s (default: the scenario's)")
    parser.add_argument("--gains", type=Path,
                        help="gains file ([controller] and [plant] values over the scenario's), "
                             "e.g. the best_gains.toml of 'python -m cosim tune'")
    parser.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"),
                        help="master algorithm (default: the scenario's)")
    parser.add_argument("--loop", choices=LOOPS, default="auto",
                        help="step loop: native (C, compiled on first use), python, or auto "
                             "(native where a C compiler is found; same results bit for bit)")
    hil = parser.add_argument_group("hardware in the loop (with --plant hil)")
    d = HILOptions()
    hil.add_argument("--hil-backend", choices=("emulator", "quanser"), default=d.backend,
                     help="device to drive (default: emulator)")
    hil.add_argument("--hil-address", default=d.address,
                     help="emulator host:port, or Quanser board id; with the emulator and no "
                          "address an emulator process is started for the run")
    hil.add_argument("--hil-watchdog", type=float, default=d.watchdog_timeout,
                     help=f"s without contact before the device is lost (default {d.watchdog_timeout:g})")
    hil.add_argument("--hil-deadline", choices=("soft", "hard"), default=d.deadline_policy,
                     help="missed deadline: count and go on (soft), or stop (hard)")
    hil.add_argument("--emulator-preset", default=d.emulator_preset,
                     help=f"parameter set of a started emulator (default {d.emulator_preset})")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--plot-lyapunov", action="store_true",
                        help="also lyapunov.png: IPBSMC's V = 1/2 s'Ms and its rate against "
                             "-sum gamma s tanh(s/phi), where the reaching condition holds")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--log", type=Path, metavar="FILE",
                        help="also write the run as a hardware log (docs/twin.md), the file "
                             "replay and identify read; with several runs (the default job, "
                             "--preset paper) FILE-<run>.csv for each")


def register(subparsers) -> None:
    """Add the ``run`` command."""
    parser = subparsers.add_parser("run", help="run one scenario",
                                   description="Co-simulate one scenario and write its files.")
    parser.add_argument("--scenario", required=True,
                        help=f"a shipped scenario name ({', '.join(shipped_scenarios())}) "
                             "or a .toml file")
    add_common_options(parser)
    parser.set_defaults(handler=run_command)


def _system(args):
    spec = load_system(args.system)
    for role in ("plant", "controller"):
        fmu = getattr(args, role)
        if role == "plant" and fmu == "hil":
            spec.replace_fmu(role, "Aero2HIL", "--plant hil")
        elif fmu:
            if not fmu.endswith(".fmu") and fmu not in FMUS:
                raise ConfigError(f"--{role} {fmu!r}: expected a project FMU "
                                  f"({', '.join(FMUS)}) or a path to a .fmu file")
            spec.replace_fmu(role, fmu, f"--{role} {fmu}")
    return spec


def _noise_of_the_own_controller(scenario, own, args):
    """``scenario`` with the noise level that ``compare`` gives every controller: the one
    calibrated on the system's own controller with the scenario's gains (``own``), so that a
    baseline run with ``--controller`` meets the noise IPBSMC meets."""
    d = scenario.disturbance
    if not d.enabled or d.std is not None:
        return scenario
    base_spec = load_system(args.system)
    base = calibrate_noise(own, base_spec, args.fmu_dir)
    return scenario.with_changes(disturbance=replace(
        d, std=(d.scale * base[0], d.scale * base[1]),
        calibrated_on=model_identifier(base_spec.components[base_spec.controller], args.fmu_dir)))


def run_cases(names: list[str], args, ran: dict | None = None) -> int:
    """Run scenarios by name or path with the command-line options; write and report. Each
    run's scenario and summary go into ``ran`` by the run's label, when given."""
    if args.step is not None and not 0 < args.step < math.inf:
        raise ConfigError(f"--step {args.step}: the communication step must be finite and > 0")
    spec = _system(args)
    hil = HILOptions(args.hil_backend, args.hil_address, args.hil_watchdog, args.hil_deadline,
                     args.emulator_preset)
    several = len(names) > 1 or args.preset != "aero2"  # one log per run then
    # Forked now, before any FMU is loaded or thread started (cosim/report/plot_worker.py)
    plotter = None if args.no_plots else PlotWorker.start()
    try:
        return _run_names(names, args, spec, hil, several, plotter, ran)
    finally:
        if plotter is not None:
            plotter.close()


def _run_names(names, args, spec, hil, several, plotter, ran) -> int:
    summaries, failed = {}, False
    for name in names:
        own = load_scenario(name)
        if args.step is not None:
            own = own.with_changes(step=args.step)
            own.check_size(f"--step {args.step:g} on {own.source or own.name}")
        controller = model_identifier(spec.components[spec.controller], args.fmu_dir)
        scenario = own.for_controller(controller)
        if args.gains is not None:
            scenario = apply_gains(scenario, args.gains)
        if args.controller:
            scenario = _noise_of_the_own_controller(scenario, own, args)
        _check_values(scenario, spec, args.fmu_dir)
        variants = preset_variants(scenario, args.preset)
        for label, variant, warning in variants:
            if warning:
                print(f"WARNING: {warning}", file=sys.stderr)
            out_dir = args.out / label  # <out>/<scenario>/, for run and the default job alike
            try:  # writable, claimed for this run, and no earlier run's files left in it
                folder = RunFolder(out_dir).claim()
            except OSError as exc:
                raise ConfigError(f"--out {args.out}: cannot write the run's folder {out_dir}: "
                                  f"{exc.strerror or exc}") from None
            with folder:
                result, summary, interrupted = _run_in(out_dir, label, variant, warning, spec,
                                                       controller, hil, args, several, plotter)
            summaries[label if len(variants) > 1 else variant.name] = summary
            if ran is not None:
                ran[label] = (variant, summary)
            rtf = summary["real_time_factor"]
            print(f"{label}: {result.status}, {summary['steps_recorded']} steps in "
                  f"{result.wall_time:.2f} s ({rtf:.0f}x real time, {result.loop} loop) -> {out_dir}"
                  if rtf else f"{label}: {result.status} -> {out_dir}")
            if result.hil is not None:
                print(format_hil_report(result.hil))
                for note in hil_warnings(result.hil):
                    print(f"WARNING: {note}", file=sys.stderr)
            if not result.complete:
                print(f"error: run {label} stopped: {result.error}; the steps before it are in "
                      f"{out_dir / 'results.csv'} (marked incomplete)", file=sys.stderr)
                failed = True
            if interrupted:
                return 130
    print()
    print(comparison_table(summaries))
    return 1 if failed else 0


def _check_values(scenario, spec, fmu_dir) -> None:
    """The scenario's and the gains file's values against the FMUs' model descriptions,
    before a folder is made for the run (an FMU file that is missing or broken is reported
    by the run itself, as before)."""
    paths = {name: resolve_fmu(ref, fmu_dir) for name, ref in spec.components.items()}
    if all(path.is_file() for path in paths.values()):
        check_scenario_values(scenario, spec, paths)


def _run_in(out_dir, label, variant, warning, spec, controller, hil, args, several, plotter):
    """One run into its claimed folder: the result, its summary, and whether Ctrl-C ended
    it."""
    files = RunFiles(out_dir, variant, plots=not args.no_plots, plotter=plotter)
    sinks = files.sinks
    if args.log is not None:
        sinks = [*sinks, LogSink(log_path(args.log, label, several), variant, spec,
                                 controller, device_description(spec, args.fmu_dir, hil))]
    interrupted = False
    try:  # the steps go to out_dir as they are recorded; memory stays flat
        result = run_scenario(variant, spec, args.fmu_dir, progress=not args.no_progress,
                              algorithm=args.algorithm, hil=hil, loop=args.loop,
                              sinks=sinks, keep_columns=False)
    except RunInterrupted as stop:  # Ctrl-C: this run's steps are written; no more runs
        result, interrupted = stop.result, True
    if warning:
        result.notes.append(warning)
    hil_notes = hil_warnings(result.hil) if result.hil is not None else []
    result.notes.extend(hil_notes)
    loop_note = _python_loop_note(args.loop, result)
    if loop_note:
        result.notes.append(loop_note)
        print(f"note: {loop_note}", file=sys.stderr)
    summary = files.finish(result, plots=not interrupted, lyapunov=args.plot_lyapunov)
    return result, summary, interrupted


def _python_loop_note(loop: str, result) -> str | None:
    """Why ``--loop auto`` ran the Python loop where it could not build or load the native
    one (None when it ran native, was asked for Python, or stepped a device)."""
    if loop != "auto" or result.loop != "python" or result.hil is not None:
        return None
    reason = unavailable_reason()
    return (f"the native step loop is unavailable ({reason}): the Python loop ran, the same "
            f"results 1.25 to 1.65 times slower" if reason else None)


def run_command(args) -> int:
    """``python -m cosim run``."""
    return run_cases([args.scenario], args)


def default_command(args) -> int:
    """``python -m cosim``: both cases of the paper's section 4, then the default study's
    bounds (:mod:`cosim.report.checks`): each case's, and the linearised loop's delay
    margins, printed and written to ``<out>/checks.json``."""
    ran: dict = {}
    status = run_cases(list(PAPER_CASES), args, ran)
    if status == 0 and args.preset == "aero2":
        print()
        print(default_checks(ran, args))
    return status


def default_checks(ran: dict, args) -> str:
    """The default study's bounds met or failed, as lines; ``checks.json`` beside the cases."""
    from cosim.report.checks import DEFAULT_BOUNDS, failed_checks, margin_failures

    checks = {case: failed_checks(DEFAULT_BOUNDS[case], _flat(ran[case][1].get("metrics") or {}))
              for case in PAPER_CASES if case in ran}
    margins, why_not = _delay_margins(ran["undisturbed"][0], args)
    if margins is not None:
        checks["margins"] = margin_failures(margins["delay_margin_s"], margins["growing"])
    lines = ["the default study's bounds (README, \"The default study\"):"]
    for name, failed in checks.items():
        lines.append(f"  {name:<12} " + ("met" if not failed else "FAILED: " + "; ".join(failed)))
    if margins is not None:
        shown = ", ".join(f"{axis} {1000 * m:.3g} ms" for axis, m in margins["delay_margin_s"].items())
        lines[-1] += f" (delay margins {shown})"
    else:
        lines.append(f"  margins      not judged: {why_not}")
    text = json.dumps({"met": not any(checks.values()), "failed": checks, "margins": margins},
                      indent=2, allow_nan=True) + "\n"
    replace_atomically(args.out / "checks.json", lambda handle: handle.write(text))
    return "\n".join(lines)


def _flat(metrics: dict) -> dict[str, float]:
    return {f"{group}.{key}": value for group, values in metrics.items()
            if isinstance(values, dict) for key, value in values.items()}


def _delay_margins(scenario, args) -> tuple[dict | None, str]:
    """Each axis' delay margin (s) and the closed loop's stability, from the linear analysis
    of the scenario as run; None and why when the loop is not the project's own. (Imported
    here: python-control takes seconds to import, and only this check needs it.)"""
    from cosim.analysis.parts import CONTROLLERS
    from cosim.analysis.summary import analyse

    spec = _system(args)
    plant = model_identifier(spec.components[spec.plant], args.fmu_dir)
    controller = model_identifier(spec.components[spec.controller], args.fmu_dir)
    if plant != "Aero2Plant" or controller not in CONTROLLERS:
        return None, (f"the linear analysis knows the project's plant and {', '.join(CONTROLLERS)}, "
                      f"not {plant} with {controller}")
    analysis = analyse(scenario, controller)
    return ({"delay_margin_s": {axis: m.delay_margin_s for axis, m in analysis.margins.items()},
             "stable": bool(analysis.stable), "growing": bool(analysis.growing)}, "")
