"""SSP export: a System Structure and Parameterization package (SSP 1.0) of a scenario's system.

The .ssp is a zip with SystemStructure.ssd (components, connectors with their units, connections, the
scenario's parameter values as inline ParameterSets, the DefaultExperiment with its step size in the form
libcosim reads, the OSP FixedStepAlgorithm annotation) and the FMUs under resources/. SSP 1.0 has no
time-varying event, so the scenario's reference and step-like disturbances travel as components: a
SignalSource FMU each (signal_fmu/), connected where the scenario applies them. The package alone then
reproduces the scenario in any SSP engine (libcosim's from_ssp_file with no further argument: tested).
Sensor noise and parameter changes have no such form: `unexported` names them.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from fmpy import read_model_description

from hosmc.config.scenario import Scenario
from hosmc.errors import ScenarioError
from hosmc.master.slave import major_version

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def signal_components(scenario: Scenario, paths: dict[str, Path]) -> list[tuple[str, dict, list[str]]]:
    """(component name, its SignalSource parameters, the inputs its outputs y[1], y[2], ... drive) for the
    reference (first, when there is one) and each disturbance; names that a scenario instance already uses
    get a `signal_` prefix. A signal the FMU cannot carry (a table) is a ScenarioError."""
    from hosmc.signal_fmu.signal_slave import parameters_of

    def carried(signal, where: str) -> dict:
        try:
            return parameters_of(signal)
        except ValueError as err:
            raise ScenarioError(scenario.path, where, str(err)) from None

    taken = {f.name for f in scenario.fmus}

    def name(base: str) -> str:
        while base in taken:
            base = f"signal_{base}"
        taken.add(base)
        return base

    found = []
    if scenario.reference is not None:
        target = scenario.reference.target
        md = read_model_description(str(paths[target]))
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        count = 0
        while f"yd[{count + 1}]" in inputs:
            count += 1
        found.append((name("reference"), carried(scenario.reference.signal, "events.reference"),
                      [f"{target}.yd[{i + 1}]" for i in range(count)]))
    for i, d in enumerate(scenario.disturbances):
        found.append((name(f"disturbance{i + 1}"), carried(d.signal, f"events.disturbances[{i}]"), [d.target]))
    return found


def unexported(scenario: Scenario) -> list[str]:
    """What of the scenario an SSP cannot carry (the package runs without it)."""
    return [f"events.noise[{i}]" for i in range(len(scenario.noise))] + \
        [f"events.parameter_changes[{i}]" for i in range(len(scenario.parameter_changes))]


def stepping_note(scenario: Scenario) -> str | None:
    """Why the exported system will not step as the scenario does, or None. SSP 1.0 carries no stepping order
    and libcosim (the SSP engine this is tested with) steps Jacobi: a Gauss-Seidel scenario is exported as
    its Jacobi twin, every connection one step late."""
    if scenario.run.algorithm == "jacobi":
        return None
    return (f"{scenario.path} steps Gauss-Seidel (run.algorithm); an SSP carries no stepping order and libcosim "
            "steps Jacobi, so the package runs as the scenario would with run.algorithm = \"jacobi\" (every "
            "connection one step late)")


def identifier(name: str) -> str:
    """A C identifier made of a name (the SSD's own names: some importers, OMSimulator's, take no other)."""
    text = re.sub(r"\W", "_", name, flags=re.ASCII)
    return text if text and not text[0].isdigit() else f"_{text}"


def _component(elements, name: str, source: str, md, parameters: dict) -> None:
    component = ET.SubElement(elements, _q("ssd", "Component"), name=name, source=source,
                              type="application/x-fmu-sharedlibrary")
    connectors = ET.SubElement(component, _q("ssd", "Connectors"))
    by_name = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        if v.causality in ("input", "output", "parameter"):
            if v.type not in _TYPES:  # libcosim, the SSP tool this export is tested with, drops Enumerations
                raise ScenarioError(source, v.name, f"an FMI {v.type} variable has no place in this SSP export: "
                                    "export the FMU built with integers (fmu_paths(..., enumerations=False))")
            c = ET.SubElement(connectors, _q("ssd", "Connector"), name=v.name, kind=v.causality)
            typed = ET.SubElement(c, _q("ssc", _TYPES[v.type]))
            if v.type == "Real" and v.unit:
                typed.set("unit", v.unit)
    if parameters:
        bindings = ET.SubElement(component, _q("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=f"{name}_parameters")
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for pname, value in parameters.items():
            kind = by_name[pname].type if pname in by_name else "Real"
            p = ET.SubElement(params, _q("ssv", "Parameter"), name=pname)
            text = str(bool(value)).lower() if kind == "Boolean" else str(int(value)) if kind == "Integer" \
                else repr(float(value))
            ET.SubElement(p, _q("ssv", kind), value=text)


def system_structure(scenario: Scenario, paths: dict[str, Path], signals: list | None = None,
                     signal_paths: dict[str, Path] | None = None) -> ET.Element:
    """The SystemStructure.ssd element of a scenario whose FMUs are at `paths` (by instance name), with the
    signal components `signals` (see signal_components) whose FMUs are at `signal_paths`."""
    for prefix, uri in NS.items():
        ET.register_namespace(prefix, uri)
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=identifier(scenario.name))
    system = ET.SubElement(root, _q("ssd", "System"), name=identifier(scenario.name))
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for spec in scenario.fmus:
        _component(elements, spec.name, f"resources/{spec.name}.fmu", read_model_description(str(paths[spec.name])),
                   spec.parameters)
    for name, parameters, _ in signals or []:
        _component(elements, name, f"resources/{name}.fmu", read_model_description(str(signal_paths[name])),
                   parameters)
    connections = ET.SubElement(system, _q("ssd", "Connections"))
    wires = list(scenario.connections) + [(f"{name}.y[{i + 1}]", target) for name, _, targets in signals or []
                                          for i, target in enumerate(targets)]
    for source, target in wires:
        s_inst, _, s_var = source.partition(".")
        t_inst, _, t_var = target.partition(".")
        ET.SubElement(connections, _q("ssd", "Connection"), startElement=s_inst, startConnector=s_var,
                      endElement=t_inst, endConnector=t_var)
    run = scenario.run
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(run.start_time_s),
                               stopTime=repr(run.start_time_s + run.horizon_s))
    annotation = ET.SubElement(ET.SubElement(experiment, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                               type="com.opensimulationplatform")
    ET.SubElement(ET.SubElement(annotation, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
                  baseStepSize=repr(run.step_size_s))
    return root


def write_ssp(scenario: Scenario, paths: dict[str, Path], out: Path, fmu_dir: Path | None = None,
              signals: list | None = None) -> Path:
    """Write `out` (.ssp zip) or, when `out` has no .ssp suffix, an unpacked SSP folder. With `fmu_dir`, the
    reference and disturbances go in as SignalSource components (built there); without, the package is the
    system structure alone; `signals` (from signal_components) when the caller has them already."""
    from hosmc.builder.package import signal_fmu
    from hosmc.runner import native_builds

    for spec in scenario.fmus:  # resources/<instance>.fmu must stay inside the package
        if not (spec.name.isidentifier() and spec.name.isascii()):
            raise ScenarioError(scenario.path, f"system.fmus.{spec.name}", "an instance name must be an identifier "
                                                                           "(it names a file of the package)")
        if major_version(read_model_description(str(paths[spec.name]))) != 2:
            raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.fmi", "the SSP export (and the libcosim "
                                "engine, which runs it) takes FMI 2.0 FMUs: SSP 1.0 describes FMI 2.0 components "
                                "here; leave `fmi` out or set it to 2")
    if signals is None:
        signals = signal_components(scenario, paths) if fmu_dir is not None else []
    signal_paths = {name: signal_fmu(fmu_dir, len(targets), native_builds()) for name, _, targets in signals}
    root = system_structure(scenario, paths, signals, signal_paths)
    ET.indent(root)
    ssd = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    files = {f"resources/{spec.name}.fmu": Path(paths[spec.name]) for spec in scenario.fmus}
    files.update({f"resources/{name}.fmu": path for name, path in signal_paths.items()})
    out = Path(out)
    if out.suffix == ".ssp":
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("SystemStructure.ssd", ssd)
            for member, path in files.items():
                archive.write(path, member)
    else:
        (out / "resources").mkdir(parents=True, exist_ok=True)
        (out / "SystemStructure.ssd").write_bytes(ssd)
        for member, path in files.items():
            (out / member).write_bytes(path.read_bytes())
    return out
