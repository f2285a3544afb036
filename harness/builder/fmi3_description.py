"""The FMI 3.0 modelDescription.xml of a hosmc FMU, written from its completed FMI 2.0 one.

Why our own writer and not pythonfmu3: pythonfmu3 is another slave API (`Fmi3Slave`) with its own binary;
the slaves here are pythonfmu `Fmi2Slave`s driven by this project's binary, whose FMI 3.0 front serves the
same Python. So the FMI 2.0 description (pythonfmu's, completed by fmu_build) is the one source, and this
module says it again in FMI 3.0's words:
    Real, Integer, Enumeration, Boolean, String  ->  Float64, Int32, Enumeration, Boolean, String
    guid                                          ->  instantiationToken (the binary checks it)
    x[1] .. x[k] (consecutive, one signature)     ->  the array x, <Dimension start="k"/> (fmu_common/arrays.py)
    SimpleType/Enumeration                        ->  EnumerationType
    ModelStructure's 1-based indices              ->  value references
and adds what FMI 3.0 has words for: display units (deg for rad), hasEventMode = false.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from xml.dom.minidom import parseString

from hosmc.fmu_common.arrays import array_runs

_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Enumeration", "Boolean": "Boolean",
          "String": "String"}
# display units FMI 3.0 tools offer beside the SI unit: (name, factor) with display = factor * value
DISPLAY_UNITS = {"rad": ("deg", 57.29577951308232), "rad/s": ("deg/s", 57.29577951308232)}
_VARIABLE_ATTRIBUTES = ("name", "valueReference", "description", "causality", "variability", "initial")
_TYPE_ATTRIBUTES = ("declaredType", "unit", "min", "max", "nominal")  # start: written per element


def _signature(scalar: ET.Element) -> tuple:
    typed = scalar[0]
    return (typed.tag, scalar.get("causality"), scalar.get("variability"), typed.get("unit"),
            typed.get("declaredType"))


def _variable(scalars: list[ET.Element], is_array: bool) -> ET.Element:
    """One FMI 3.0 variable from one scalar, or from the scalars of an array (in element order)."""
    first = scalars[0]
    typed = first[0]
    element = ET.Element(_TYPES[typed.tag])
    for key in _VARIABLE_ATTRIBUTES:
        if first.get(key) is not None:
            element.set(key, first.get(key))
    for key in _TYPE_ATTRIBUTES:
        if typed.get(key) is not None:
            element.set(key, typed.get(key))
    if typed.get("unit") in DISPLAY_UNITS:
        element.set("displayUnit", DISPLAY_UNITS[typed.get("unit")][0])
    if is_array:
        name = first.get("name")
        element.set("name", name[:name.index("[")])
        element.set("description", "; ".join(f"{s.get('name')}: {s.get('description')}" for s in scalars))
    starts = [s[0].get("start") for s in scalars]
    if all(start is not None for start in starts):
        if typed.tag == "String":
            for start in starts:
                ET.SubElement(element, "Start", value=start)
        else:
            element.set("start", " ".join(starts))
    if is_array:
        ET.SubElement(element, "Dimension", start=str(len(scalars)))
    return element


def time_value_reference(fmi2_xml: bytes) -> int:
    """The value reference of FMI 3.0's independent variable `time`: one past the slave's last (the binary is
    compiled with it, HOSMC_TIME_VR, and answers fmi3GetFloat64 of it with the instance's time)."""
    return 1 + max((int(v.get("valueReference")) for v in ET.fromstring(fmi2_xml).find("ModelVariables")), default=-1)


def fmi3_description(fmi2_xml: bytes) -> bytes:
    """The FMI 3.0 modelDescription.xml for the FMI 2.0 one of the same FMU (same value references, and the
    independent variable `time` that FMI 3.0 requires, 2.4.7.4)."""
    old = ET.fromstring(fmi2_xml)
    cs = old.find("CoSimulation")
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": old.get("modelName"), "instantiationToken": old.get("guid"),
        "description": old.get("description", ""), "author": old.get("author", ""), "version": old.get("version", ""),
        "generationTool": f"hosmc (FMI 3.0 front; slave packaged by {old.get('generationTool', 'pythonfmu')})",
        "generationDateAndTime": old.get("generationDateAndTime", ""), "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": cs.get("modelIdentifier"), "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false"})
    units = old.find("UnitDefinitions")
    if units is not None:
        new_units = ET.SubElement(root, "UnitDefinitions")
        for unit in units:
            new_unit = ET.SubElement(new_units, "Unit", name=unit.get("name"))
            for base in unit:
                ET.SubElement(new_unit, "BaseUnit", dict(base.attrib))
            if unit.get("name") in DISPLAY_UNITS:
                name, factor = DISPLAY_UNITS[unit.get("name")]
                ET.SubElement(new_unit, "DisplayUnit", name=name, factor=repr(factor))
    types = old.find("TypeDefinitions")
    if types is not None:
        new_types = ET.SubElement(root, "TypeDefinitions")
        for simple in types:
            enumeration = simple.find("Enumeration")
            if enumeration is None:
                continue
            new_type = ET.SubElement(new_types, "EnumerationType", name=simple.get("name"))
            for item in enumeration:
                ET.SubElement(new_type, "Item", dict(item.attrib))
    categories = ET.SubElement(root, "LogCategories")
    for category in old.find("LogCategories") if old.find("LogCategories") is not None else ():
        ET.SubElement(categories, "Category", name=category.get("name"),
                      description=category.get("description", "").replace("fmi2", "fmi3"))
    experiment = old.find("DefaultExperiment")
    if experiment is not None:
        ET.SubElement(root, "DefaultExperiment", dict(experiment.attrib))

    scalars = list(old.find("ModelVariables"))
    by_vr = {int(s.get("valueReference")): s for s in scalars}
    runs = array_runs((vr, s.get("name"), _signature(s)) for vr, s in by_vr.items())
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(variables, "Float64", name="time", valueReference=str(time_value_reference(fmi2_xml)),
                  description="Simulation time", causality="independent", variability="continuous", unit="s")
    skipped: set[int] = set()
    for head, (_, k) in runs.items():
        skipped.update(range(head + 1, head + k))
    index_to_vr = {}
    for index, scalar in enumerate(scalars, start=1):
        vr = int(scalar.get("valueReference"))
        index_to_vr[index] = vr
        if vr in skipped:
            continue
        group = [by_vr[vr + i] for i in range(runs[vr][1])] if vr in runs else [scalar]
        variables.append(_variable(group, vr in runs))
    # FMI 3.0 names an array by its value reference: an element's unknown or dependency is its array's
    head_of = {vr: head for head, (_, k) in runs.items() for vr in range(head, head + k)}

    def fmi3_vr(index: str) -> int:
        vr = index_to_vr[int(index)]
        return head_of.get(vr, vr)

    structure = ET.SubElement(root, "ModelStructure")
    old_structure = old.find("ModelStructure")
    for section, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        seen = set()
        for unknown in old_structure.find(section) if old_structure.find(section) is not None else ():
            vr = fmi3_vr(unknown.get("index"))
            if vr in seen:
                continue
            seen.add(vr)
            attributes = {"valueReference": str(vr)}
            if unknown.get("dependencies") is not None:
                depends = dict.fromkeys(fmi3_vr(i) for i in unknown.get("dependencies").split())
                attributes["dependencies"] = " ".join(map(str, depends))
            ET.SubElement(structure, tag, attributes)
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
