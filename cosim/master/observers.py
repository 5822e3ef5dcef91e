"""Observers: they watch a run and record it; they never change it.

:class:`Recorder` names the columns of the array the step loop fills (one row copy of the
system's value frame per step, no per-variable work) and counts the steps recorded;
:class:`Progress` drives a progress bar; :class:`TimingRecorder` records a device's timing
after every step (:mod:`cosim.hil.device`).
"""
from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from cosim.exceptions import FMUError
from cosim.hil.device import COUNTERS, TIMING_LOCALS

from .slave import Slave, real_array, vr_array
from .system import System


class Recorder:
    """Record, at every step k, what each slave used and produced in that step.

    Columns: every input of every slave (the value it was given for [t_k, t_k + h]), and
    every output that is not connected to anything. A sampled-data slave's output (a
    controller's s, e) is read after its step k, which computed it from the inputs at t_k;
    the plant's outputs after its step k are its state at t_{k+1}, so its unconnected ones
    (the true state) are recorded as they were before step k, at t_k, like the measurements
    its connected outputs fed into row k (row 0: the values after initialisation). Connected
    outputs are not repeated: their value is the input they feed. A column is named after
    its variable, or ``Component.variable`` where two slaves share the name.

    Pass :attr:`raw` as the algorithm's ``record`` and the recorder as (part of) its
    observer: the loop fills the rows, the observer counts them.
    """

    def __init__(self, system: System, steps: int, t0: float, h: float) -> None:
        self.t0, self.h = t0, h
        connected = {(c.source, c.source_var) for c in system.spec.connections}
        entries = []  # (component, variable, unit, index in the port's inputs + outputs)
        port_offsets = {}  # where each port's inputs start in the system's frame
        offset = 0
        for port in system.ordered_ports():
            variables = port.slave.variables
            port_offsets[port.name] = offset
            offset += len(port.input_names) + len(port.output_names)
            entries += [(port.name, n, variables[n].unit, i) for i, n in enumerate(port.input_names)]
            entries += [(port.name, n, variables[n].unit, len(port.input_names) + i)
                        for i, n in enumerate(port.output_names) if (port.name, n) not in connected]
        # The frame holds every port's buffers in this order: one row copy records a step.
        self.raw = np.zeros((steps, system.frame_size))
        counts: dict[str, int] = {}
        for _, name, _, _ in entries:
            counts[name] = counts.get(name, 0) + 1
        self.columns: dict[str, int] = {}
        self.units: dict[str, str | None] = {}
        for comp, name, unit, local in entries:
            label = name if counts[name] == 1 else f"{comp}.{name}"
            self.columns[label] = port_offsets[comp] + local
            self.units[label] = unit
        self.steps_done = 0
        plant = system.ports[system.spec.plant]
        plant_outputs = {port_offsets[plant.name] + len(plant.input_names) + i
                         for i in range(len(plant.output_names))}
        self._at_step_start = [index for index in self.columns.values() if index in plant_outputs]
        frame = np.frombuffer(system.frame, dtype=np.float64, count=system.frame_size)
        self._initial = frame[self._at_step_start].copy()  # recorded after initialisation

    def __call__(self, k: int, t: float) -> None:
        self.steps_done = k + 1

    def result(self) -> dict[str, np.ndarray]:
        """The recorded steps as named columns (``time`` first)."""
        n = self.steps_done
        out = {"time": self.t0 + np.arange(n) * self.h}
        start_of_step = dict(zip(self._at_step_start, self._initial))
        for label, index in self.columns.items():
            if index in start_of_step:
                out[label] = np.concatenate(([start_of_step[index]], self.raw[:n - 1, index]))[:n]
            else:
                out[label] = self.raw[:n, index]
        return out


def replace_atomically(path: Path, write: Callable[[TextIO], None]) -> Path:
    """Write ``path`` through ``write(handle)`` under a private name in the same folder,
    push it to disk, then rename it over ``path``: a kill, a full disk or an error while
    writing leaves the old file or none, never a cut-short one under the real name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with partial.open("w", newline="", encoding="utf-8") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path


def write_result_csv(path: Path, columns: dict[str, np.ndarray],
                     units: dict[str, str | None], status: str) -> None:
    """A CSV of ``columns`` with units in the header (``theta [rad]``) after a status line,
    put in place only once every row is on disk (:func:`replace_atomically`)."""
    names = list(columns)
    data = np.column_stack([columns[n] for n in names]) if names else np.zeros((0, 0))

    def write(handle: TextIO) -> None:
        handle.write(f"# status: {status}\n")
        writer = csv.writer(handle)
        writer.writerow([f"{n} [{units.get(n) or '1'}]" for n in names])
        for row in data:
            writer.writerow([repr(float(v)) if math.isfinite(v) else str(v) for v in row])

    replace_atomically(path, write)


def read_result_csv(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """Read a file of :func:`write_result_csv`: (columns by bare name, status)."""
    with Path(path).open(encoding="utf-8") as handle:
        status = handle.readline().removeprefix("# status:").strip()
        header = next(csv.reader([handle.readline()]))
        data = np.loadtxt(handle, delimiter=",", ndmin=2)
    names = [h.rsplit(" [", 1)[0] for h in header]
    return {n: data[:, i] if data.size else np.zeros(0) for i, n in enumerate(names)}, status


class Progress:
    """A tqdm bar updated every ``every`` steps (off when ``enabled`` is false)."""

    def __init__(self, steps: int, label: str, enabled: bool = True, every: int = 250) -> None:
        self.every = every
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=steps, desc=label, unit="step", leave=False, mininterval=0.2)

    def __call__(self, k: int, t: float) -> None:
        # Called after every step (Python loop) or after every chunk (native loop).
        if self.bar is not None and k + 1 - self.bar.n >= self.every:
            self.bar.update(k + 1 - self.bar.n)

    def close(self) -> None:
        """Remove the bar."""
        if self.bar is not None:
            self.bar.close()


class TimingRecorder:
    """Observer: the HIL slave's lateness and round trip after every step."""

    def __init__(self, slave: Slave, steps: int) -> None:
        self.slave = slave
        self.vrs = vr_array([slave.variables[n].value_reference for n in TIMING_LOCALS])
        self.values = real_array([0.0] * len(TIMING_LOCALS))
        self.data = np.full((steps, len(TIMING_LOCALS)), np.nan)
        self.steps_done = 0

    def __call__(self, k: int, t: float) -> None:
        self.slave.get_reals(self.vrs, self.values)
        self.data[k] = self.values
        self.steps_done = k + 1

    def report(self, step: float) -> dict[str, Any]:
        """The HIL report: lateness and round-trip statistics and the slave's counters."""
        n = self.steps_done
        report: dict[str, Any] = {"steps": n, "step_s": step}
        for i, name in enumerate(TIMING_LOCALS):
            values = self.data[:n, i]
            values = values[np.isfinite(values)]
            report[name] = ({"median_s": float(np.median(values)),
                             "p99_s": float(np.percentile(values, 99)),
                             "max_s": float(values.max())} if len(values) else None)
        try:
            report.update(self.slave.get_values(list(COUNTERS)))
        except FMUError as exc:
            report["counters_error"] = str(exc)
        return report
