"""The project's completion of pythonfmu's model description: units, bounds, and a
ModelStructure with the Outputs, their dependencies and the InitialUnknowns, which
pythonfmu's leaves out, and the names of the choice parameters' codes (GuardedSlave.to_xml
applies it to every FMU)."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from .annotations import CHOICES_TOOL
from .variables import UNIT_BASE, Var


def complete_model_description(root: Element, variables: tuple[Var, ...],
                               output_dependencies: dict[str, tuple[str, ...]],
                               initial_dependencies: dict[str, tuple[str, ...]]) -> Element:
    """``root`` (pythonfmu's fmiModelDescription) with what ``variables`` declare: each
    variable's unit, min and max, the UnitDefinitions, and a ModelStructure whose Outputs
    depend on ``output_dependencies`` (output name -> inputs; absent: none) and whose
    InitialUnknowns depend on ``initial_dependencies`` (absent: on everything), and a
    vendor annotation naming the codes of the choice parameters (:data:`CHOICES_TOOL`)."""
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
        number = int if var.kind == "Integer" else float  # an Integer's bounds are integers
        if var.minimum is not None:
            type_node.set("min", repr(number(var.minimum)))
        if var.maximum is not None:
            type_node.set("max", repr(number(var.maximum)))
    if units_used:
        unit_defs = Element("UnitDefinitions")
        for unit in units_used:
            SubElement(SubElement(unit_defs, "Unit", name=unit), "BaseUnit",
                       {k: str(v) for k, v in UNIT_BASE[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, unit_defs)
    _annotate_choices(root, [v for v in variables if v.choices])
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


def _annotate_choices(root: Element, choice_variables: list[Var]) -> None:
    if not choice_variables:
        return
    annotations = root.find("VendorAnnotations")
    if annotations is None:
        annotations = Element("VendorAnnotations")
        # FMI 2.0's order: ... DefaultExperiment, VendorAnnotations, ModelVariables
        root.insert(list(root).index(root.find("ModelVariables")), annotations)
    choices = SubElement(SubElement(annotations, "Tool", name=CHOICES_TOOL), "Choices")
    for var in choice_variables:
        node = SubElement(choices, "Variable", name=var.name)
        for code, name in enumerate(var.choices, start=1):
            SubElement(node, "Item", name=name, value=str(code))
