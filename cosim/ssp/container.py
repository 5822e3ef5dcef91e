"""The loop as one container FMU, built with fmu-manipulation-toolbox (a test dependency,
imported only here), with the values of the SSP export as start values."""
from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

from cosim.master.system import SIGNAL_SOURCE, SystemSpec
from cosim.scenarios.scenario import Scenario

from .export import ExportedComponent, export_components, value_text


def export_container(scenario: Scenario, spec: SystemSpec, fmu_dir: Path | str,
                     out_path: Path | str, sequential: bool = True) -> Path:
    """One container FMU of the system's components, built with fmu-manipulation-toolbox.

    The container carries the same values as the SSP (as start values of the embedded
    FMUs) and exposes, as ``Component.variable``, every output of every component and every
    input that no link feeds (those the scenario's signals feed in the system file: the
    references, unused under the internal reference, and the disturbance, 0 unless set).
    With ``sequential`` the embedded FMUs step one after the other in the system's order,
    each with the outputs just computed by the previous ones (Gauss-Seidel, as
    ``python -m cosim``); without it, all from the values of the previous step (Jacobi).
    The toolbox's warning about the loop (its FMUs are initialised before the loop's values
    arrive, as in any master) is silenced; its errors are not.

    Raises
    ------
    ConfigError
        As :func:`export_components`.
    """
    components = export_components(scenario, spec, fmu_dir)
    out = Path(out_path).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
    level = toolbox_log.level
    toolbox_log.setLevel(max(level, logging.ERROR))
    try:
        with tempfile.TemporaryDirectory(prefix="container_") as tmp:
            _make_container(components, spec, scenario.step, sequential, Path(tmp), out.name)
            shutil.move(str(Path(tmp) / out.name), out)
    finally:
        toolbox_log.setLevel(level)
    return out


def _make_container(components: list[ExportedComponent], spec: SystemSpec, step: float,
                    sequential: bool, work: Path, filename: str) -> None:
    from fmu_manipulation_toolbox.assembly import AssemblyNode

    node = AssemblyNode(filename, step_size=step, sequential=sequential,
                        auto_link=False, auto_input=False, auto_output=False)
    for comp in components:
        fmu_file = f"{comp.name}.fmu"
        (work / fmu_file).write_bytes(comp.fmu.read_bytes())
        node.add_fmu(fmu_file)
        for var_name, value in comp.values.items():
            node.add_start_value(fmu_file, var_name, value_text(comp.variables[var_name], value))
        linked = {c.target_var for c in spec.connections
                  if c.target == comp.name and c.source != SIGNAL_SOURCE}
        for var_name, var in comp.variables.items():
            if var.causality == "output":
                node.add_output(fmu_file, var_name, f"{comp.name}.{var_name}")
            elif var.causality == "input" and var_name not in linked:
                node.add_input(f"{comp.name}.{var_name}", fmu_file, var_name)
    for conn in spec.connections:
        if SIGNAL_SOURCE not in (conn.source, conn.target):
            node.add_link(f"{conn.source}.fmu", conn.source_var, f"{conn.target}.fmu",
                          conn.target_var)
    node.make_fmu(work)
