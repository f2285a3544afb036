"""Build the two FMUs with pythonfmu and complete their model descriptions.

pythonfmu writes no units, ranges or InitialUnknowns, so `fmpy validate` fails on what it builds as is
(fmi-notes.md). After the build the modelDescription.xml is rewritten from the slaves' own variable
metadata: unit and min/max on every variable that has them, the UnitDefinitions they use, and a
ModelStructure whose Outputs and InitialUnknowns declare no direct feedthrough (outputs change only in doStep).
"""
from __future__ import annotations

import importlib
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString

from pythonfmu import FmuBuilder

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER_NAME, PLANT_NAME = "ArbfnnHosmc", "CartPole"

# SI exponents of every unit the FMUs use (kg, m, s, rad)
UNITS = {
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "kg": {"kg": 1}, "s": {"s": 1}, "1/s": {"s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "N.s/m": {"kg": 1, "s": -1},
}
_OPTIONS = dict(needsExecutionTool=False, canHandleVariableCommunicationStepSize=True,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def build_controller(out_dir: Path, n: int = 2) -> Path:
    """DIR/ArbfnnHosmc.fmu for system order n (n fixes the number of x and yd ports)."""
    if n < 1:
        raise ValueError(f"--n must be at least 1, got {n}")
    return _build(ROOT / "fmu_src" / "arbfnn_hosmc_slave.py", out_dir / f"{CONTROLLER_NAME}.fmu",
                  "fmu_src.arbfnn_hosmc_slave", CONTROLLER_NAME, {"n": n})


def build_plant(out_dir: Path) -> Path:
    """DIR/CartPole.fmu."""
    return _build(ROOT / "plant_fmu" / "cart_pole_slave.py", out_dir / f"{PLANT_NAME}.fmu",
                  "plant_fmu.cart_pole_slave", PLANT_NAME, {})


def build_all(out_dir: Path, n: int = 2) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return build_controller(out_dir, n), build_plant(out_dir)


def _build(script: Path, dest: Path, module: str, class_name: str, newargs: dict) -> Path:
    saved_path = list(sys.path)
    try:
        fmu = FmuBuilder.build_FMU(script, dest=dest, project_files=[script.parent], newargs=newargs or None,
                                   **_OPTIONS)
    finally:
        sys.path[:] = saved_path  # the builder leaves the script's folder on sys.path
    slave = getattr(importlib.import_module(module), class_name)(instance_name="metadata", **newargs)
    complete_model_description(Path(fmu), slave.variable_meta)
    return Path(fmu)


def complete_model_description(fmu: Path, meta: dict[str, dict]) -> None:
    """Rewrite modelDescription.xml inside `fmu` with units, ranges, UnitDefinitions and InitialUnknowns."""
    with zipfile.ZipFile(fmu) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    used = set()
    outputs = []
    for index, var in enumerate(root.find("ModelVariables"), start=1):
        info = meta.get(var.get("name"), {})
        typed = var[0]
        if info.get("unit"):
            typed.set("unit", info["unit"])
            used.add(info["unit"])
        for key in ("min", "max"):
            if info.get(key) is not None:
                typed.set(key, repr(float(info[key])) if typed.tag == "Real" else str(int(info[key])))
        if var.get("causality") == "output":
            outputs.append(index)
    if used:
        definitions = ET.Element("UnitDefinitions")
        for name in sorted(used):
            unit = ET.SubElement(definitions, "Unit", name=name)
            ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, definitions)
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    for tag in ("Outputs", "InitialUnknowns"):
        section = ET.SubElement(structure, tag)
        for index in outputs:
            ET.SubElement(section, "Unknown", index=str(index), dependencies="")
    for element in root.iter():  # drop pythonfmu's pretty-printing before printing again
        if element.text is not None and not element.text.strip():
            element.text = None
        element.tail = None
    entries["modelDescription.xml"] = parseString(ET.tostring(root, "UTF-8")).toprettyxml(encoding="UTF-8")
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
