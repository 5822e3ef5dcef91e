"""The project's completion of pythonfmu's model description: units, bounds, and a
ModelStructure with the Outputs, their dependencies and the InitialUnknowns, which
pythonfmu's leaves out (GuardedSlave.to_xml applies it to every FMU)."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from .variables import UNIT_BASE, Var


def complete_model_description(root: Element, variables: tuple[Var, ...],
                               output_dependencies: dict[str, tuple[str, ...]],
                               initial_dependencies: dict[str, tuple[str, ...]]) -> Element:
    """``root`` (pythonfmu's fmiModelDescription) with what ``variables`` declare: each
    variable's unit, min and max, the UnitDefinitions, and a ModelStructure whose Outputs
    depend on ``output_dependencies`` (output name -> inputs; absent: none) and whose
    InitialUnknowns depend on ``initial_dependencies`` (absent: on everything)."""
    by_name = {v.name: v for v in variables}
    index = {}
    units_used = []
    for i, node in enumerate(root.find("ModelVariables"), start=1):
        var = by_name[node.get("name")]
        index[var.name] = i
        type_node = node[0]
        if var.unit:
            type_node.set("unit", var.unit)
            if var.unit not in units_used:
                units_used.append(var.unit)
        if var.minimum is not None:
            type_node.set("min", repr(float(var.minimum)))
        if var.maximum is not None:
            type_node.set("max", repr(float(var.maximum)))
    if units_used:
        unit_defs = Element("UnitDefinitions")
        for unit in units_used:
            SubElement(SubElement(unit_defs, "Unit", name=unit), "BaseUnit",
                       {k: str(v) for k, v in UNIT_BASE[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, unit_defs)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = SubElement(structure, "InitialUnknowns")
        for var in outputs:
            deps = output_dependencies.get(var.name, ())
            SubElement(out_node, "Unknown", index=str(index[var.name]),
                       dependencies=" ".join(str(index[d]) for d in deps))
            attrib = {"index": str(index[var.name])}
            if var.name in initial_dependencies:
                attrib["dependencies"] = " ".join(
                    str(index[d]) for d in sorted(initial_dependencies[var.name], key=index.get))
            SubElement(init_node, "Unknown", attrib)
    return root
