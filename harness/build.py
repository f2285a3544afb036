"""Build the two FMUs with pythonfmu and complete their model descriptions.

pythonfmu writes no units, ranges or InitialUnknowns, so `fmpy validate` fails on what it builds as is
(fmi-notes.md). After the build the modelDescription.xml is rewritten from the slaves' own variable
metadata: unit and min/max on every variable that has them, the UnitDefinitions they use, and a
ModelStructure whose Outputs and InitialUnknowns declare no direct feedthrough (outputs change only in doStep).
"""
from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString

import fmpy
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
_SOURCES = {CONTROLLER_NAME: (ROOT / "fmu_src", "arbfnn_hosmc_slave"),  # package, slave module
            PLANT_NAME: (ROOT / "plant_fmu", "cart_pole_slave")}
FRONT_SOURCE = Path(__file__).resolve().parent / "native" / "fmi2_front.c"
_OPTIONS = dict(needsExecutionTool=False, canHandleVariableCommunicationStepSize=True,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def build_controller(out_dir: Path, n: int = 2) -> Path:
    """DIR/ArbfnnHosmc.fmu for system order n (n fixes the number of x and yd ports)."""
    if n < 1:
        raise ValueError(f"--n must be at least 1, got {n}")
    return build_package(*_SOURCES[CONTROLLER_NAME], out_dir / f"{CONTROLLER_NAME}.fmu", CONTROLLER_NAME, {"n": n})


def build_plant(out_dir: Path) -> Path:
    """DIR/CartPole.fmu."""
    return build_package(*_SOURCES[PLANT_NAME], out_dir / f"{PLANT_NAME}.fmu", PLANT_NAME, {})


def build_all(out_dir: Path, n: int = 2) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return build_controller(out_dir, n), build_plant(out_dir)


def _digest(package: Path, newargs: dict) -> tuple[list[Path], str]:
    shared = ROOT / "fmu_src" / "slave_base.py"  # both slaves derive from it; each FMU ships a copy
    sources = sorted(set(package.glob("*.py")) | {shared})
    digest = hashlib.sha256(repr(sorted(newargs.items())).encode()
                            + b"".join(f.name.encode() + f.read_bytes() for f in sources)
                            + FRONT_SOURCE.read_bytes()).hexdigest()[:10]  # the front is built in too
    return sources, digest


def is_current(fmu: Path, n: int | None = None) -> bool:
    """Whether a built-in FMU was built from the sources as they are now (its slave module names the digest)."""
    is_controller = fmu.name == f"{CONTROLLER_NAME}.fmu"
    package, slave = _SOURCES[CONTROLLER_NAME if is_controller else PLANT_NAME]
    newargs = {"n": n or 2} if is_controller else {}
    try:
        with zipfile.ZipFile(fmu) as archive:
            return f"resources/{slave}_{_digest(package, newargs)[1]}.py" in archive.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def build_package(package: Path, slave_module: str, dest: Path, class_name: str, newargs: dict,
                  import_name: str | None = None, direct_slots: bool = True) -> Path:
    """Build one FMU from a package holding a HosmcSlave (`slave_module`, class `class_name`) and its core;
    `import_name` is the package's importable name when it is not the folder's name (a test fixture);
    `direct_slots=False` leaves every call to pythonfmu (for comparisons).

    The slave and core carry names unique to their sources and build arguments.

    pythonfmu imports the slave module by name, and Python caches modules by name: with plain names, a
    process that loaded one build (say n = 3) would run its cached code for every later one (n = 2).
    So the FMU ships `<package>_<digest>` and a slave module `<slave>_<digest>` importing it.
    """
    sources, digest = _digest(package, newargs)
    core, module = f"{package.name}_{digest}", f"{slave_module}_{digest}"
    saved_path = list(sys.path)

    def forget_staged_modules() -> None:  # a loaded FMU of the same sources leaves them in sys.modules, and
        for name in [m for m in sys.modules if m == module or m == core or m.startswith(core + ".")]:
            del sys.modules[name]  # pythonfmu's rewrite of n would then read the cached module's source

    forget_staged_modules()
    with tempfile.TemporaryDirectory(prefix="hosmc_build_") as tmp:
        stage = Path(tmp)
        (stage / core).mkdir()
        for f in sources:
            if f.stem != slave_module:
                shutil.copy2(f, stage / core / f.name)
        text = (package / f"{slave_module}.py").read_text()
        text = text.replace("from fmu_src.slave_base ", f"from {core}.slave_base ")
        (stage / f"{module}.py").write_text(text.replace(f"from {package.name}.", f"from {core}."))
        try:
            fmu = Path(FmuBuilder.build_FMU(stage / f"{module}.py", dest=dest, project_files=[stage / core],
                                            newargs=newargs or None, **_OPTIONS))
        finally:
            sys.path[:] = saved_path  # the builder leaves the script's folder on sys.path
            forget_staged_modules()  # the staged copies are gone with the folder
    slave = getattr(importlib.import_module(f"{import_name or package.name}.{slave_module}"), class_name)(
        instance_name="metadata", **newargs)
    complete_model_description(fmu, slave.variable_meta)
    install_front(fmu, class_name, direct_slots=direct_slots)
    return fmu


class BuildError(RuntimeError):
    """The FMI front could not be compiled (no C compiler, or no Python headers)."""


def python_installation() -> dict[str, str]:
    """Where the building interpreter lives: what the front needs to start Python in a non-Python host."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    sites = [p for p in [*site.getsitepackages(), sysconfig.get_paths()["purelib"]] if p]
    info = {"libpython": os.path.join(libdir, soname), "home": sys.base_prefix,
            "site": ":".join(dict.fromkeys(sites)), "include": sysconfig.get_paths()["include"]}
    for key in ("libpython", "home", "site"):
        if any(ch in info[key] for ch in "'\\\"\n"):
            raise BuildError(f"the Python {key} path {info[key]!r} contains a quote or backslash")
    return info


def elf_symbols(binary: bytes, names: set[str]) -> dict[str, int]:
    """Values of the named symbols in a 64-bit little-endian ELF file's .symtab (static symbol table)."""
    import struct

    if binary[:4] != b"\x7fELF" or binary[4] != 2 or binary[5] != 1:
        return {}
    shoff, = struct.unpack_from("<Q", binary, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", binary, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", binary, shoff + i * shentsize) for i in range(shnum)]
    found = {}
    for sh_name, sh_type, _, _, offset, size, link, _, _, entsize in sections:
        if sh_type != 2 or not entsize:  # SHT_SYMTAB
            continue
        strtab_offset = sections[link][4]
        for i in range(size // entsize):
            st_name, _, _, _, value, _ = struct.unpack_from("<IBBHQQ", binary, offset + i * entsize)
            end = binary.index(b"\0", strtab_offset + st_name)
            name = binary[strtab_offset + st_name:end].decode("ascii", "replace")
            if name in names:
                found[name] = value
    return found


def compile_front(model_identifier: str, out: Path, finalize_delta: int = 0, direct_slots: bool = False) -> Path:
    """Compile harness/native/fmi2_front.c for one FMU (it forwards to <id>_pythonfmu.so beside it);
    direct_slots only for a slave that serves the slot table (fmu_src.slave_base.HosmcSlave)."""
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None:
        raise BuildError("no C compiler (gcc or cc) on PATH: the FMI front cannot be built")
    py = python_installation()
    if not os.path.exists(os.path.join(py["include"], "Python.h")):
        raise BuildError(f"no Python.h under {py['include']}: install the Python development headers")
    if not os.path.exists(py["libpython"]):
        raise BuildError(f"no shared libpython at {py['libpython']} (a Python built with --enable-shared is needed)")
    headers = Path(fmpy.__file__).parent / "c-code"
    cmd = [compiler, "-shared", "-fPIC", "-O2", "-o", str(out), str(FRONT_SOURCE), f"-I{py['include']}",
           f"-I{headers}", f'-DHOSMC_INNER="{model_identifier}_pythonfmu.so"',
           f'-DHOSMC_LIBPYTHON="{py["libpython"]}"', f'-DHOSMC_PYHOME="{py["home"]}"',
           f'-DHOSMC_SITE="{py["site"]}"', f"-DHOSMC_FINALIZE_DELTA=({finalize_delta}L)",
           f"-DHOSMC_SLOT_TABLE={int(direct_slots)}", "-ldl"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise BuildError(f"compiling the FMI front failed:\n{done.stderr}")
    return out


def install_front(fmu: Path, model_identifier: str, direct_slots: bool = False) -> None:
    """Put the front in as binaries/linux64/<id>.so; pythonfmu's binary moves to <id>_pythonfmu.so.

    direct_slots: the slave is a HosmcSlave, whose inputs and outputs the front reads and writes itself.
    """
    if not sys.platform.startswith("linux"):
        return  # the front is written for Linux; elsewhere the FMU keeps pythonfmu's binary alone
    inner = f"binaries/linux64/{model_identifier}.so"
    with zipfile.ZipFile(fmu) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist()}
    symbols = elf_symbols(entries[inner], {"fmi2Instantiate", "finalizePythonInterpreter"})
    delta = symbols["finalizePythonInterpreter"] - symbols["fmi2Instantiate"] if len(symbols) == 2 else 0
    if not delta:
        print(f"warning: {inner} has no finalizePythonInterpreter symbol: processes that load this FMU may "
              "abort at exit (pythonfmu's defect)", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="hosmc_front_") as tmp:
        front = compile_front(model_identifier, Path(tmp) / "front.so", delta, direct_slots).read_bytes()
    entries[f"binaries/linux64/{model_identifier}_pythonfmu.so"] = entries.pop(inner)
    entries[inner] = front
    _write_zip(fmu, entries)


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
    _write_zip(fmu, entries)


def _write_zip(path: Path, entries: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = 0o755 << 16 if name.endswith((".so", ".dll")) else 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, data)
