"""The system for other FMI tools as an SSP 1.0 package.

:func:`export_ssp` writes a ``.ssp`` (a zip): ``SystemStructure.ssd`` with the components
of a system file, their connectors, the connections between them, the scenario's parameter
values as inline parameter sets, a DefaultExperiment, and the FMUs under ``resources/``.
The SSD is validated against the SSP 1.0 schemas that ship with FMPy before it is written.
:func:`cosim.ssp.container.export_container` builds one container FMU of the same
components and values.

An SSP has no signal source: the scenario's ``scenario.*`` signals are not exported. The
references become the controller's internal sinusoids (``internal_reference = true`` and the
``*_ref_*`` parameters); the disturbance cannot be expressed, and a scenario with one is
refused. libcosim reads its step from the DefaultExperiment's ``osp:FixedStepAlgorithm``
annotation, which asks for no worker threads: pythonfmu FMUs share one interpreter and its
lock, so threads cannot step them in parallel, and with its default worker threads libcosim
ran 10 times slower (30 s scenario: 3 s instead of 0.3 s). OMSimulator's importer takes the
system's kind and step only from its own annotation on the system (``org.openmodelica``:
``oms:FixedStepMaster`` with ``stepSize``, a weakly coupled system of FMUs), which is
written too. Element names are written with the prefixes ``ssd``, ``ssc``, ``ssv``, ``osp``
and ``oms``: libcosim and OMSimulator read the file with parsers that are not
namespace-aware and look for exactly these prefixes.
"""
from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.exceptions import ConfigError
from cosim.fmus.lookup import resolve_fmu
from cosim.master.choices import choices_of
from cosim.master.slave import typed_value
from cosim.master.system import DIRECT_SYSTEM, SIGNAL_SOURCE, SystemSpec
from cosim.scenarios.scenario import Scenario
from cosim.studies.plan import check_scenario_values
from fmu_src.reference import Sinusoid

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSD_NAME = "SystemStructure.ssd"
REFERENCE_FIELDS = ("amplitude", "frequency", "phase", "offset")
REFERENCE_INPUTS = ("theta_ref", "psi_ref", "theta_ref_dot", "psi_ref_dot", "theta_ref_ddot",
                    "psi_ref_ddot")
"""Controller inputs that the internal reference replaces."""
_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


@dataclass
class ExportedComponent:
    """One component as exported: its FMU, its variables and the values bound to it."""

    name: str
    fmu: Path
    variables: dict[str, Any]
    """FMPy model variables by name."""
    units: dict[str, Any]
    """FMPy base units by unit name (the FMU's UnitDefinitions)."""
    values: dict[str, bool | int | float]
    """Parameter values to bind, as the runner would set them."""
    connectors: list[str]
    """Variables exposed as connectors: the connected ones and every output."""


def _internal_sinusoid(reference: Any) -> Sinusoid | None:
    """``reference`` as the controller's internal reference (one sinusoid plus an offset),
    or None when it cannot be one (steps, ramps, several sinusoids)."""
    if isinstance(reference, Sinusoid):
        return reference
    as_sinusoid = getattr(reference, "as_sinusoid", None)
    return as_sinusoid() if as_sinusoid is not None else None


def internal_reference_values(scenario: Scenario) -> dict[str, bool | float]:
    """Controller parameters that make it track the scenario's reference sinusoids itself
    (see :func:`exportable` for the references that can be expressed so)."""
    values: dict[str, bool | float] = {"internal_reference": True}
    for axis, ref in (("theta", scenario.reference_theta), ("psi", scenario.reference_psi)):
        plain = _internal_sinusoid(ref)
        if plain is None:
            raise ConfigError(_inexpressible(scenario, axis, ref))
        for name in REFERENCE_FIELDS:
            values[f"{axis}_ref_{name}"] = float(getattr(plain, name))
    return values


def _inexpressible(scenario: Scenario, axis: str, ref: Any) -> str:
    where = scenario.source if scenario.source is not None else f"scenario {scenario.name!r}"
    if getattr(ref, "steps", ()):
        field, what = "steps", "a prefiltered step"
    elif getattr(ref, "ramps", ()):
        field, what = "ramps", "a prefiltered ramp"
    elif len(getattr(ref, "sinusoids", ())) > 1:
        field, what = "sinusoids", "a sum of sinusoids"
    else:
        field, what = "", f"a {type(ref).__name__}"
    name = f"reference.{axis}" + (f".{field}" if field else "")
    return (f"{where}: field {name!r}: {what} cannot be expressed by the controller's internal "
            "reference (one sinusoid plus an offset), which an SSP or a container FMU uses; "
            f"export a scenario whose reference.{axis} is one sinusoid")


def exportable(scenario: Scenario) -> None:
    """Raise :class:`ConfigError` if ``scenario`` needs a signal source: its disturbance, or
    a reference that is not one sinusoid plus an offset (steps, ramps, several sinusoids)."""
    if scenario.disturbance.enabled:
        raise ConfigError(f"{scenario.source}: field 'disturbance.enabled' is true: the noise on "
                          "dVp/dVy needs a signal source, which an SSP or a container FMU does "
                          "not have; export a scenario without a disturbance")
    for axis, ref in (("theta", scenario.reference_theta), ("psi", scenario.reference_psi)):
        if _internal_sinusoid(ref) is None:
            raise ConfigError(_inexpressible(scenario, axis, ref))


def _connected(spec: SystemSpec, name: str) -> list[str]:
    return [c.target_var if c.target == name else c.source_var for c in spec.connections
            if SIGNAL_SOURCE not in (c.source, c.target) and name in (c.source, c.target)]


def export_components(scenario: Scenario, spec: SystemSpec,
                      fmu_dir: Path | str) -> list[ExportedComponent]:
    """The components of ``spec`` in its stepping order, with the values to bind.

    Raises
    ------
    ConfigError
        For a disturbed scenario, a scenario field naming no parameter of its FMU, or a
        scenario signal that feeds anything but the controller's reference inputs or the
        plant's disturbance inputs.
    """
    from fmpy import read_model_description

    exportable(scenario)
    for conn in spec.connections:
        if conn.source == SIGNAL_SOURCE and not (
                (conn.target == spec.controller and conn.target_var in REFERENCE_INPUTS)
                or (conn.target == spec.plant and conn.target_var in ("dVp", "dVy"))):
            raise ConfigError(f"{spec.source}: connection '{conn}': a scenario signal into "
                              f"{conn.target}.{conn.target_var} has no equivalent in an SSP")
    paths = {name: resolve_fmu(ref, Path(fmu_dir)) for name, ref in spec.components.items()}
    check_scenario_values(scenario, spec, paths)
    # As the runner sets them: the defaults the FMU has, then the scenario's own values.
    settings = {spec.plant: (scenario.plant_start_values(), scenario.plant_values),
                spec.controller: (scenario.controller_start_values(), scenario.controller_values)}
    if spec.estimator is not None:
        settings[spec.estimator] = (scenario.estimator_start_values(), scenario.estimator_values)
    components = []
    for name in spec.order:
        path = paths[name]
        md = read_model_description(str(path), validate=False)
        variables = {v.name: v for v in md.modelVariables}
        defaults, overrides = settings.get(name, ({}, {}))
        values = {**{k: v for k, v in defaults.items() if k in variables}, **overrides}
        # Each as its FMU takes it: a choice parameter's name as its Integer code.
        choices = choices_of(path)
        values = {k: typed_value(f"{name}.{k}", variables[k].type, v, choices.get(k, ()))
                  for k, v in values.items()}
        if name == spec.controller:
            reference = internal_reference_values(scenario)
            absent = [n for n in reference if n not in variables]
            if absent:
                raise ConfigError(f"{path.name} has no parameter {absent[0]!r}: it needs its "
                                  "reference inputs, which an SSP cannot feed")
            values.update(reference)
        outputs = [n for n, v in variables.items() if v.causality == "output"]
        connected = set(_connected(spec, name))
        missing = sorted(connected - set(variables))
        if missing:
            raise ConfigError(f"{spec.source}: a connection names {name}.{missing[0]}, which "
                              f"{path.name} does not have")
        connectors = [n for n in variables if n in connected or n in outputs]
        units = {u.name: u.baseUnit for u in md.unitDefinitions if u.baseUnit is not None}
        components.append(ExportedComponent(name, path, variables, units, values, connectors))
    return components


def _xs_double(value: float) -> str:
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(float(value))


def value_text(var: Any, value: Any) -> str:
    if var.type == "Boolean":
        return "true" if bool(value) else "false"
    if var.type in ("Integer", "Enumeration"):
        return str(int(value))
    if var.type == "Real":
        return _xs_double(float(value))
    return str(value)


def _unit_of(var: Any, units: dict[str, Any]) -> str | None:
    """The unit of a Real variable, if its FMU defines it (an SSP unit needs its base)."""
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
    return unit if var.type == "Real" and unit in units else None


def _units_element(tag: str, names: list[str], units: dict[str, Any]):
    from lxml import etree

    element = etree.Element(tag)
    for name in names:
        unit = etree.SubElement(element, f"{{{NS['ssc']}}}Unit", name=name)
        base = units[name]
        attrs = {f: str(getattr(base, f)) for f in _BASE_UNIT_FIELDS
                 if getattr(base, f) != (1.0 if f == "factor" else 0)}
        etree.SubElement(unit, f"{{{NS['ssc']}}}BaseUnit", **attrs)
    return element


def _parameter_set(comp: ExportedComponent, set_name: str):
    from lxml import etree

    ssv = f"{{{NS['ssv']}}}"
    pset = etree.Element(f"{ssv}ParameterSet", version="1.0", name=set_name,
                         nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]})
    params = etree.SubElement(pset, f"{ssv}Parameters")
    used_units = []
    for name, value in comp.values.items():
        var = comp.variables[name]
        param = etree.SubElement(params, f"{ssv}Parameter", name=name)
        typed = etree.SubElement(param, f"{ssv}{var.type}", value=value_text(var, value))
        unit = _unit_of(var, comp.units)
        if unit:
            typed.set("unit", unit)
            used_units += [unit] if unit not in used_units else []
    if used_units:
        pset.append(_units_element(f"{ssv}Units", used_units, comp.units))
    return pset


def build_ssd(scenario: Scenario, spec: SystemSpec, components: list[ExportedComponent]):
    """The ``SystemStructure.ssd`` document (an lxml element tree)."""
    from lxml import etree

    ssd, ssc = f"{{{NS['ssd']}}}", f"{{{NS['ssc']}}}"
    root = etree.Element(f"{ssd}SystemStructureDescription", version="1.0",
                         name=f"{spec.source.stem}_{scenario.name}",
                         generationTool="ipbsmc-aero2 cosim.ssp",
                         nsmap=NS)
    if scenario.description:
        root.set("description", scenario.description)
    system = etree.SubElement(root, f"{ssd}System", name=spec.source.stem)
    if spec.description:
        system.set("description", spec.description)
    elements = etree.SubElement(system, f"{ssd}Elements")
    all_units: dict[str, Any] = {}
    used_units: list[str] = []
    for comp in components:
        element = etree.SubElement(elements, f"{ssd}Component", name=comp.name, type=FMU_TYPE,
                                   source=f"resources/{comp.name}.fmu",
                                   implementation="CoSimulation")
        connectors = etree.SubElement(element, f"{ssd}Connectors")
        for var_name in comp.connectors:
            var = comp.variables[var_name]
            connector = etree.SubElement(connectors, f"{ssd}Connector", name=var_name,
                                         kind=var.causality)
            typed = etree.SubElement(connector, f"{ssc}{var.type}")
            unit = _unit_of(var, comp.units)
            if unit:
                typed.set("unit", unit)
                used_units += [unit] if unit not in used_units else []
        all_units = {**comp.units, **all_units}
        if comp.values:
            bindings = etree.SubElement(element, f"{ssd}ParameterBindings")
            binding = etree.SubElement(bindings, f"{ssd}ParameterBinding")
            values = etree.SubElement(binding, f"{ssd}ParameterValues")
            values.append(_parameter_set(comp, f"{comp.name}_{scenario.name}"))
    connections = etree.SubElement(system, f"{ssd}Connections")
    for conn in spec.connections:
        if SIGNAL_SOURCE not in (conn.source, conn.target):
            etree.SubElement(connections, f"{ssd}Connection", startElement=conn.source,
                             startConnector=conn.source_var, endElement=conn.target,
                             endConnector=conn.target_var)
    oms = f"{{{NS['oms']}}}"
    annotation = etree.SubElement(etree.SubElement(system, f"{ssd}Annotations"),
                                  f"{ssc}Annotation", type="org.openmodelica")
    information = etree.SubElement(etree.SubElement(annotation, f"{oms}Annotations"),
                                   f"{oms}SimulationInformation")
    # The tolerances are required attributes of OMSimulator's master; a fixed-step master
    # of FMUs without event iteration does not use them.
    etree.SubElement(information, f"{oms}FixedStepMaster", description="oms-ma",
                     stepSize=_xs_double(scenario.step), absoluteTolerance="0.0001",
                     relativeTolerance="0.0001")
    if used_units:
        root.append(_units_element(f"{ssd}Units", used_units, all_units))
    experiment = etree.SubElement(root, f"{ssd}DefaultExperiment", startTime="0.0",
                                  stopTime=_xs_double(scenario.duration))
    annotation = etree.SubElement(etree.SubElement(experiment, f"{ssd}Annotations"),
                                  f"{ssc}Annotation", type="com.opensimulationplatform")
    algorithm = etree.SubElement(annotation, f"{{{NS['osp']}}}Algorithm")
    etree.SubElement(algorithm, f"{{{NS['osp']}}}FixedStepAlgorithm",
                     baseStepSize=_xs_double(scenario.step), numWorkerThreads="0")
    return root


def schema_errors(root) -> list[str]:
    """Problems of an SSD against the SSP 1.0 schemas shipped with FMPy (empty: valid).

    The SSD schema admits any content in ``ssd:ParameterValues``: each inline
    ``ssv:ParameterSet`` is checked against the parameter-values schema as well.
    """
    import fmpy
    from lxml import etree

    schema_dir = Path(fmpy.__file__).parent / "ssp" / "schema"
    errors = []
    checks = [(root, "SystemStructureDescription.xsd")]
    checks += [(pset, "SystemStructureParameterValues.xsd")
               for pset in root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NS)]
    for element, xsd in checks:
        schema = etree.XMLSchema(etree.parse(str(schema_dir / xsd)))
        if not schema.validate(etree.fromstring(etree.tostring(element))):
            errors += [f"{xsd}: line {e.line}: {e.message}" for e in schema.error_log]
    return errors


def export_ssp(scenario: Scenario, spec: SystemSpec, fmu_dir: Path | str,
               out_path: Path | str) -> Path:
    """Write ``scenario`` on the system ``spec`` as an SSP 1.0 package.

    Parameters
    ----------
    scenario : Scenario
        Its parameter set, gains and model copy become parameter bindings, its references
        the controller's internal reference, its duration and step the DefaultExperiment.
    spec : SystemSpec
        The system file's components and connections (``scenario.*`` ones left out).
    fmu_dir : Path or str
        Where the project's FMUs are found (built there if missing).
    out_path : Path or str
        The ``.ssp`` file to write.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ConfigError
        For a disturbed scenario (``disturbance.enabled``), a field naming no parameter, or
        an SSD that does not validate against the SSP 1.0 schema (nothing is written).
    """
    from lxml import etree

    components = export_components(scenario, spec, fmu_dir)
    root = build_ssd(scenario, spec, components)
    errors = schema_errors(root)
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ConfigError(f"{spec.source}: the exported {SSD_NAME} is not valid SSP 1.0: "
                          f"{errors[0]}{more}")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    xml = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    with zipfile.ZipFile(out, "w") as archive:
        archive.writestr(zipfile.ZipInfo(SSD_NAME), xml, compress_type=zipfile.ZIP_DEFLATED)
        for comp in components:
            archive.write(comp.fmu, f"resources/{comp.name}.fmu", compress_type=zipfile.ZIP_STORED)
    return out


def fmpy_parameter_set(ssp_file: Path):
    """The SSD's bindings as the ``parameter_set`` argument of ``fmpy.ssp.simulate_ssp``
    (which does not apply bindings itself): names prefixed with the component, typed values
    (its setter tests ``value != 0.0``, which the string "false" would pass)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    convert = {"Real": float, "Integer": int, "Boolean": lambda text: text == "true"}
    result = ParameterSet(name="bindings")
    for component in read_ssd(str(ssp_file)).system.elements:
        for binding in component.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    if p.type not in convert:  # fmpy.ssp's setter knows no String
                        raise ConfigError(
                            f"{ssp_file}: {component.name}.{p.name} is a {p.type} parameter, "
                            f"which fmpy.ssp cannot set: export the system without it (e.g. "
                            f"--system {DIRECT_SYSTEM}) or run the package in libcosim")
                    param = Parameter(name=f"{component.name}.{p.name}")
                    param.type, param.value = p.type, convert[p.type](p.value)
                    result.parameters.append(param)
    return result
