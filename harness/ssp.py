"""SSP export: a System Structure and Parameterization package (SSP 1.0) of a scenario's system.

The .ssp is a zip with SystemStructure.ssd (components, connectors, connections, the scenario's parameter
values as inline ParameterSets, the DefaultExperiment) and the FMUs under resources/. SSP 1.0 has no
notion of a time-varying event: the reference, disturbances and noise of a scenario stay in the scenario
and are applied by the engine that runs it (our master, or libcosim through its manipulators).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from fmpy import read_model_description

from .errors import ScenarioError
from .scenario import Scenario

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def system_structure(scenario: Scenario, paths: dict[str, Path]) -> ET.Element:
    """The SystemStructure.ssd element of a scenario whose FMUs are at `paths` (by instance name)."""
    for prefix, uri in NS.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=scenario.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=scenario.name)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for spec in scenario.fmus:
        md = read_model_description(str(paths[spec.name]))
        component = ET.SubElement(elements, _q("ssd", "Component"), name=spec.name,
                                  source=f"resources/{spec.name}.fmu", type="application/x-fmu-sharedlibrary")
        connectors = ET.SubElement(component, _q("ssd", "Connectors"))
        by_name = {v.name: v for v in md.modelVariables}
        for v in md.modelVariables:
            if v.causality in ("input", "output", "parameter"):
                c = ET.SubElement(connectors, _q("ssd", "Connector"), name=v.name, kind=v.causality)
                typed = ET.SubElement(c, _q("ssc", _TYPES[v.type]))
                if v.type == "Real" and v.unit:
                    typed.set("unit", v.unit)
        if spec.parameters:
            bindings = ET.SubElement(component, _q("ssd", "ParameterBindings"))
            binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
            pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=f"{spec.name}_parameters")
            params = ET.SubElement(pset, _q("ssv", "Parameters"))
            for name, value in spec.parameters.items():
                kind = by_name[name].type if name in by_name else "Real"
                p = ET.SubElement(params, _q("ssv", "Parameter"), name=name)
                text = str(bool(value)).lower() if kind == "Boolean" else str(int(value)) if kind == "Integer" \
                    else repr(float(value))
                ET.SubElement(p, _q("ssv", kind), value=text)
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    for source, target in scenario.connections:
        s_inst, _, s_var = source.partition(".")
        t_inst, _, t_var = target.partition(".")
        ET.SubElement(connections, _q("ssd", "Connection"), startElement=s_inst, startConnector=s_var,
                      endElement=t_inst, endConnector=t_var)
    run = scenario.run
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(run.start_time_s),
                  stopTime=repr(run.start_time_s + run.horizon_s))
    return root


def write_ssp(scenario: Scenario, paths: dict[str, Path], out: Path) -> Path:
    """Write `out` (.ssp zip) or, when `out` has no .ssp suffix, an unpacked SSP folder."""
    for spec in scenario.fmus:  # resources/<instance>.fmu must stay inside the package
        if not (spec.name.isidentifier() and spec.name.isascii()):
            raise ScenarioError(scenario.path, f"system.fmus.{spec.name}", "an instance name must be an identifier "
                                                                           "(it names a file of the package)")
    root = system_structure(scenario, paths)
    ET.indent(root)
    ssd = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    out = Path(out)
    if out.suffix == ".ssp":
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("SystemStructure.ssd", ssd)
            for spec in scenario.fmus:
                archive.write(paths[spec.name], f"resources/{spec.name}.fmu")
    else:
        (out / "resources").mkdir(parents=True, exist_ok=True)
        (out / "SystemStructure.ssd").write_bytes(ssd)
        for spec in scenario.fmus:
            (out / "resources" / f"{spec.name}.fmu").write_bytes(Path(paths[spec.name]).read_bytes())
    return out
