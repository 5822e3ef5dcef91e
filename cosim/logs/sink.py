"""The recording sink that streams a run into a log (``run --log FILE``): the voltages that
reached the motors, the encoders, the rate channels and the references, under the comment
lines that say what produced it (:mod:`cosim.logs.provenance`). Like results.csv the file
says ``# status: incomplete`` until its last row is on disk (it is a
:class:`~cosim.master.results_file.ResultFile` of the log's columns).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.exceptions import ConfigError

from cosim.fmus.lookup import model_identifier, resolve_fmu
from cosim.hil.device import declares_device
from cosim.hil.options import HILOptions
from cosim.master.recording import Layout
from cosim.master.results_file import ResultFile
from cosim.master.system import SystemSpec
from cosim.scenarios.scenario import Scenario

from .format import COLUMNS
from .provenance import run_comments


def recorded_label(names: list[str] | set[str], component: str, variable: str) -> str | None:
    """The recorder's column of ``component.variable`` (its bare name unless two slaves
    share it), or None when it is not recorded."""
    qualified = f"{component}.{variable}"
    if qualified in names:
        return qualified
    return variable if variable in names else None


def log_sources(names: list[str] | set[str], spec: SystemSpec) -> dict[str, str]:
    """Which recorded column gives each log column (:data:`~cosim.logs.format.COLUMNS`) of
    a run on ``spec``: the plant's inputs ``Vp``, ``Vy`` (and ``dVp``, ``dVy``), its sensor
    outputs where they are recorded (the input they feed: the estimator's ``theta_enc``...,
    or the controller's), the controller's reference inputs. Columns it cannot find are
    left out."""
    plant = spec.plant
    feeds = {}
    for c in spec.connections:
        if c.source == plant:
            feeds.setdefault(c.source_var, (c.target, c.target_var))
    wanted = {"Vp": (plant, "Vp"), "Vy": (plant, "Vy"), "dVp": (plant, "dVp"),
              "dVy": (plant, "dVy"), "theta_ref": (spec.controller, "theta_ref"),
              "psi_ref": (spec.controller, "psi_ref")}
    for output in ("theta", "psi", "theta_dot", "psi_dot"):
        wanted[output] = feeds.get(output, (plant, output))
    found = {}
    for name, (component, variable) in wanted.items():
        label = recorded_label(names, component, variable)
        if label is not None:
            found[name] = label
    return found


def motor_voltages(chunk: dict[str, np.ndarray], sources: dict[str, str], v_max: float,
                   device: bool) -> dict[str, np.ndarray]:
    """``Vp``, ``Vy`` at the motors from a chunk of recorded columns: the command after the
    plant's limit plus the matched disturbance (V), as the plant adds them; a device's
    slave limits the sum once more (what it writes to the amplifier)."""
    out = {}
    for name in ("Vp", "Vy"):
        volts = np.clip(chunk[sources[name]], -v_max, v_max)
        if f"d{name}" in sources:
            volts = volts + chunk[sources[f"d{name}"]]
            if device:
                volts = np.clip(volts, -v_max, v_max)
        out[name] = volts
    return out


class LogSink:
    """Sink (:mod:`cosim.master.recording`): the run's log at ``path``, streamed.

    Parameters
    ----------
    path : Path
        The log file.
    scenario : Scenario
        The scenario as it runs (its limit ``V_max``, and the comments).
    spec : SystemSpec
        The system it runs on.
    controller : str
        The controller's model identifier (for the comments).
    device : str or None
        What the device in the loop is (``Aero2HIL, backend emulator``), None for a
        simulated plant.
    """

    def __init__(self, path: Path, scenario: Scenario, spec: SystemSpec, controller: str,
                 device: str | None = None) -> None:
        self.path = Path(path)
        self.spec = spec
        self.v_max = scenario.plant_parameters().V_max
        self.device = device is not None
        self._file = ResultFile(self.path, run_comments(scenario, spec, controller, device))
        self._sources: dict[str, str] = {}
        self._names: list[str] = []

    def start(self, layout: Layout) -> None:
        self._sources = log_sources(layout.names, self.spec)
        missing = [n for n in ("Vp", "Vy", "theta", "psi") if n not in self._sources]
        if missing:
            raise ConfigError(f"--log {self.path}: the system {self.spec.source} records no "
                             f"{', '.join(missing)} of its plant {self.spec.plant}")
        self._names = ["t", *(n for n in COLUMNS if n != "t" and n in self._sources)]
        self._file.start(Layout(self._names, {n: COLUMNS[n] for n in self._names},
                                layout.steps, layout.t0, layout.h))

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        out = {"t": chunk["time"],
               **motor_voltages(chunk, self._sources, self.v_max, self.device)}
        for name in self._names[1:]:
            out.setdefault(name, chunk[self._sources[name]])
        self._file.add(out)

    def close(self, status: str) -> None:
        self._file.close(status)


def log_path(base: Path, label: str, several: bool) -> Path:
    """The log of the run ``label`` for ``--log base``: ``base`` itself for one run, else
    ``base`` with ``-<label>`` before its suffix (``run.csv`` -> ``run-undisturbed.csv``)."""
    base = Path(base)
    return base.with_name(f"{base.stem}-{label}{base.suffix or '.csv'}") if several else base


def device_description(spec: SystemSpec, fmu_dir: Path, hil: HILOptions) -> str | None:
    """What the device in the loop of ``spec`` is, for a log's comments; None when the plant
    is simulated."""
    reference = spec.components[spec.plant]
    if not declares_device(resolve_fmu(reference, fmu_dir)):
        return None
    where = (f" at {hil.address}" if hil.address else
             f", an emulator the run started (preset {hil.emulator_preset})"
             if hil.backend == "emulator" else ", the first board")
    return f"{model_identifier(reference, fmu_dir)}, backend {hil.backend}{where}"
