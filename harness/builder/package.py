"""Build FMUs: pythonfmu packages the slave, this project's binary replaces pythonfmu's, and the model
description is completed.

What an FMU's resources hold:
    hosmc_<id>_<digest>/          one parent package named for the sources and build arguments
        fmu_common/               the shared slave base and the adapter the binary drives
        <package>/                the slave's own package (fmu_src, plant_fmu, or a user's)
    <id>_<digest>.py              the entry module the binary imports: the slave class with its build
                                  arguments (such as n) and the adapter's open_instance
    hosmc_python.txt              the interpreter recorded at build (docs/internals.md, "Where Python comes from")
Relative imports inside the packages resolve within the parent, so two builds never share modules in one
process (Python caches modules by name) and no import string is rewritten.

pythonfmu writes no units, ranges or InitialUnknowns, so `fmpy validate` fails on what it builds as is:
after the build the modelDescription.xml is completed from the slaves' own variable metadata.
"""
from __future__ import annotations

import hashlib
import importlib
import os
import platform
import shutil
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

from hosmc.builder.fmi3_description import fmi3_description, time_value_reference
from hosmc.config.catalog import BUILTIN_FMUS, CONTROLLER, PLANTS
from hosmc.errors import BuildError  # noqa: F401 (raised here; importers take it from either place)

PLANT_NAME = "CartPole"  # the benchmark's plant

# SI exponents of every unit the FMUs use (kg, m, s, rad)
UNITS = {
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "kg": {"kg": 1}, "s": {"s": 1}, "1/s": {"s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1}, "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2}, "N/m3": {"kg": 1, "m": -2, "s": -2},
}
# model identifier: (package import name, slave module, class)
_SOURCES = {name: (f.package, f.module, name) for name, f in BUILTIN_FMUS.items()}
COMMON = "hosmc.fmu_common"
_OPTIONS = dict(needsExecutionTool=False, canHandleVariableCommunicationStepSize=True,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def _folder(package: str) -> Path:
    return Path(importlib.import_module(package).__file__).resolve().parent


def binary_sources() -> list[Path]:
    """The binary's C source and its protocol header."""
    return sorted((_folder(COMMON) / "binary").glob("*.[ch]"))


FMI_VERSIONS = (2, 3)


def check_fmi(fmi: int) -> int:
    """`fmi` when it is a version this project builds, else BuildError."""
    if fmi not in FMI_VERSIONS:
        raise BuildError(f"FMI version {fmi!r} is not built: choose 2 or 3")
    return fmi


def build_controller(out_dir: Path, n: int = 2, enumerations: bool = True, fmi: int = 2) -> Path:
    """DIR/ArbfnnHosmc.fmu for system order n (n fixes the number of x and yd ports) and FMI version `fmi`.
    `enumerations=False` declares `law` an Integer instead of an Enumeration (for libcosim, which drops FMI
    2.0 Enumerations)."""
    if n < 1:
        raise BuildError(f"the system order n must be at least 1, got {n}")
    return build_package(*_SOURCES[CONTROLLER], Path(out_dir) / f"{CONTROLLER}.fmu", {"n": n},
                         enumerations=enumerations, fmi=check_fmi(fmi))


def build_plant(out_dir: Path, name: str = PLANT_NAME, fmi: int = 2) -> Path:
    """DIR/NAME.fmu for a built-in plant (default the benchmark's CartPole) and FMI version `fmi`."""
    return build_package(*_SOURCES[name], Path(out_dir) / f"{name}.fmu", {}, fmi=check_fmi(fmi))


def build_all(out_dir: Path, n: int = 2, fmi: int = 2) -> tuple[Path, ...]:
    """The controller for order n and every built-in plant in out_dir, as FMI `fmi` FMUs."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return (build_controller(out_dir, n, fmi=fmi), *(build_plant(out_dir, name, fmi) for name in PLANTS))


def _python_sources(package: str, into: str) -> list[tuple[str, Path]]:
    """(place inside the FMU's parent package, file) of every Python file of a package, subpackages included."""
    root = _folder(package)
    return [(f"{into}/{f.relative_to(root).as_posix()}", f) for f in sorted(root.rglob("*.py"))
            if "__pycache__" not in f.parts]


def _digest(package: str, class_name: str, build_args: dict, binding: bool,
            enumerations: bool = True, fmi: int = 2) -> tuple[list[tuple[str, Path]], str]:
    """The sources an FMU ships (place, file) and a digest of everything that makes it (sources, binary,
    arguments)."""
    sources = _python_sources(package, package.rsplit(".", 1)[-1]) + _python_sources(COMMON, "fmu_common")
    # the interpreter by its real path: python, python3 and python3.11 are one interpreter, and processes that
    # name it differently must not rebuild each other's FMUs in a shared folder
    identity = (class_name, sorted(build_args.items()), binding, os.path.realpath(sys.executable),
                sys.version_info[:2], *(() if enumerations else ("integer enumerations",)),
                *(() if fmi == 2 else (f"FMI {fmi}",)))
    digest = hashlib.sha256(repr(identity).encode()
                            + b"".join(place.encode() + f.read_bytes() for place, f in sources)
                            + b"".join(f.name.encode() + f.read_bytes() for f in binary_sources()))
    return sources, digest.hexdigest()[:10]


def is_built(fmu: Path, package: str, class_name: str, build_args: dict, enumerations: bool = True,
             fmi: int = 2) -> bool:
    """Whether `fmu` was built from the sources as they are now, with these arguments (its entry module names
    the digest)."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            digest = _digest(package, class_name, build_args, True, enumerations, fmi)[1]
            return f"resources/{class_name}_{digest}.py" in archive.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def is_current(fmu: Path, n: int | None = None, enumerations: bool = True, fmi: int = 2) -> bool:
    """Whether a built-in FMU was built from the sources as they are now."""
    identifier = fmu.name[:-len(".fmu")]
    if identifier not in _SOURCES:
        return False
    package, _, class_name = _SOURCES[identifier]
    return is_built(fmu, package, class_name, {"n": n or 2} if identifier == CONTROLLER else {}, enumerations, fmi)


def signal_fmu(fmu_dir: Path, outputs: int, native: bool = False) -> Path:
    """The signal-source FMU with `outputs` outputs (the signal and its derivatives) in fmu_dir/signals/ (its
    native build in signals/native/), built there unless current."""
    if native:
        from hosmc.builder.native import build_native, is_current_native

        dest = Path(fmu_dir) / "signals" / "native" / f"SignalSource_{outputs}.fmu"
        if not is_current_native(dest, "SignalSource", outputs):
            build_native("SignalSource", dest, outputs)
        return dest
    dest = Path(fmu_dir) / "signals" / f"SignalSource_{outputs}.fmu"
    if not is_built(dest, "hosmc.signal_fmu", "SignalSource", {"outputs": outputs}):
        build_package("hosmc.signal_fmu", "signal_slave", "SignalSource", dest, {"outputs": outputs})
    return dest


_ENTRY = '''"""Entry module of the {identifier} FMU, written by the hosmc build: the slave class with its build
arguments, and the adapter that the FMU's binary drives."""
from {parent}.fmu_common.adapter import open_instance  # noqa: F401 (the binary calls it)
from {parent}.{package}.{module} import {cls} as _Slave

BUILD_ARGUMENTS = {args!r}


class {cls}(_Slave):
    def __init__(self, **kwargs):
        super().__init__(**{{**BUILD_ARGUMENTS, **kwargs}})
'''


def build_package(package: str, slave_module: str, class_name: str, dest: Path, build_args: dict | None = None,
                  binding: bool = True, enumerations: bool = True, fmi: int = 2) -> Path:
    """Build dest (an .fmu) from the HosmcSlave or plain pythonfmu slave `class_name` in the module
    `slave_module` of the importable package `package`; build_args are passed to the class (such as n).
    binding=False builds the binary without the direct binding (every call through Python, for comparisons).
    fmi=3 writes an FMI 3.0 FMU: the same Python, the FMI 3.0 description (fmi3_description.py) and front.

    The FMU is written under a temporary name and renamed, so a failed build never leaves an FMU behind."""
    build_args = dict(build_args or {})
    dest = Path(dest)
    sources, digest = _digest(package, class_name, build_args, binding, enumerations, fmi)
    identifier = class_name
    parent, entry = f"hosmc_{identifier.lower()}_{digest}", f"{identifier}_{digest}"
    own_package = package.rsplit(".", 1)[-1]
    saved_path = list(sys.path)

    def forget_staged_modules() -> None:  # the staged copies are gone with their folder
        for name in [m for m in sys.modules if m == entry or m == parent or m.startswith(parent + ".")]:
            del sys.modules[name]

    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hosmc_build_") as tmp:
        stage = Path(tmp) / "stage"
        (stage / parent / "fmu_common").mkdir(parents=True)
        (stage / parent / own_package).mkdir()
        (stage / parent / "__init__.py").write_text(
            f'"""The Python of the {identifier} FMU (hosmc build {digest})."""\n')
        for place, f in sources:
            (stage / parent / place).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, stage / parent / place)
        (stage / f"{entry}.py").write_text(_ENTRY.format(identifier=identifier, parent=parent, package=own_package,
                                                         module=slave_module, cls=class_name, args=build_args))
        built = Path(tmp) / f"{identifier}.fmu"
        forget_staged_modules()
        try:
            FmuBuilder.build_FMU(stage / f"{entry}.py", dest=built, project_files=[stage / parent], **_OPTIONS)
        except Exception as err:
            raise BuildError(f"pythonfmu could not package {package}.{slave_module}.{class_name}: {err}") from err
        finally:
            sys.path[:] = saved_path  # the builder leaves the script's folder on sys.path
            forget_staged_modules()
        slave = getattr(importlib.import_module(f"{package}.{slave_module}"), class_name)(
            instance_name="metadata", **build_args)
        guid = complete_model_description(built, getattr(slave, "variable_meta", {}), enumerations)
        install_binary(built, identifier, entry, guid, binding, fmi)
        partial = dest.with_name(f".{dest.name}.{os.getpid()}.partial")
        shutil.copyfile(built, partial)
        os.replace(partial, dest)
    return dest


def python_record() -> str:
    """resources/hosmc_python.txt: the building interpreter, which a non-Python host starts by default."""
    if any(ch in sys.executable for ch in "\r\n"):
        raise BuildError(f"the Python executable path {sys.executable!r} contains a line break")
    return ("# The Python interpreter that this FMU's binary starts in a host that is not Python.\n"
            "# HOSMC_PYTHON (a Python executable) in the environment comes first; python3 on PATH comes last.\n"
            f"executable={sys.executable}\nversion={sys.version_info[0]}.{sys.version_info[1]}\n")


# the Python FMUs' binary: the instance core, the resource location, the Python host, binding and back end
PYTHON_BINARY_SOURCES = ("hosmc_instances.c", "hosmc_location.c", "python_host.c", "python_binding.c",
                         "python_backend.c")


def compile_binary(out: Path, identifier: str, entry: str, guid: str, binding: bool = True, fmi: int = 2,
                   time_vr: int | None = None) -> Path:
    """Compile the Python back end and the instance core (fmu_common/binary/: PYTHON_BINARY_SOURCES) with the
    FMI 2.0 or 3.0 front for one FMU. It links
    no libpython (-Wl,--no-undefined proves it): the Python C API is resolved at run time from the process;
    only the front's fmi2* / fmi3* functions are exported (-fvisibility=hidden)."""
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None:
        raise BuildError("no C compiler (gcc or cc) on PATH: the FMU's binary cannot be built")
    include = sysconfig.get_paths()["include"]
    if not os.path.exists(os.path.join(include, "Python.h")):
        raise BuildError(f"no Python.h under {include}: install the Python development headers")
    folder = _folder(COMMON) / "binary"
    cmd = [compiler, "-shared", "-fPIC", "-O2", "-Wall", "-fvisibility=hidden", "-o", str(out),
           *[str(folder / f) for f in PYTHON_BINARY_SOURCES], str(folder / f"fmi{fmi}_front.c"), f"-I{include}",
           f"-I{Path(fmpy.__file__).parent / 'c-code'}", f"-I{folder}",
           f'-DHOSMC_MODEL_IDENTIFIER="{identifier}"', f'-DHOSMC_GUID="{guid}"', f'-DHOSMC_SLAVE_MODULE="{entry}"',
           f'-DHOSMC_SLAVE_CLASS="{identifier}"', *([] if binding else ["-DHOSMC_NO_BINDING=1"]),
           *([] if time_vr is None else [f"-DHOSMC_TIME_VR={int(time_vr)}u"]),
           "-Wl,--no-undefined", "-ldl", "-lpthread", "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise BuildError(f"compiling the FMU's binary failed:\n{done.stderr}")
    return out




def binary_folder(fmi: int) -> str:
    """binaries/<this>: FMI 2.0's platform name (linux64), or FMI 3.0's platform tuple (x86_64-linux)."""
    machine = {"amd64": "x86_64", "arm64": "aarch64"}.get(platform.machine().lower(), platform.machine().lower())
    return "linux64" if fmi == 2 else f"{machine}-linux"


def install_binary(fmu: Path, identifier: str, entry: str, guid: str, binding: bool = True, fmi: int = 2) -> None:
    """binaries/<platform>/<id>.so becomes this project's binary; pythonfmu's binaries for other platforms go
    (they have the defects this binary exists to fix), and the interpreter record goes into resources. For
    FMI 3.0 the model description is written anew (fmi3_description.py)."""
    if not sys.platform.startswith("linux"):
        raise BuildError("the hosmc FMU binary is built on Linux only (README: What works where)")
    with zipfile.ZipFile(fmu) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist()
                   if not info.filename.startswith("binaries/")}
    time_vr = None
    if fmi == 3:
        time_vr = time_value_reference(entries["modelDescription.xml"])
        entries["modelDescription.xml"] = fmi3_description(entries["modelDescription.xml"])
    with tempfile.TemporaryDirectory(prefix="hosmc_binary_") as tmp:
        entries[f"binaries/{binary_folder(fmi)}/{identifier}.so"] = compile_binary(
            Path(tmp) / "binary.so", identifier, entry, guid, binding, fmi, time_vr).read_bytes()
    entries["resources/hosmc_python.txt"] = python_record().encode()
    _write_zip(fmu, entries)


def complete_model_description(fmu: Path, meta: dict[str, dict], enumerations: bool = True) -> str:
    """Rewrite modelDescription.xml inside `fmu` with units, ranges, UnitDefinitions, TypeDefinitions (the
    integers with named values as Enumerations, unless `enumerations` is False) and InitialUnknowns;
    returns the FMU's GUID."""
    with zipfile.ZipFile(fmu) as archive:
        entries = {info.filename: archive.read(info) for info in archive.infolist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    used = set()
    outputs = []
    types: dict[str, tuple] = {}
    for index, var in enumerate(root.find("ModelVariables"), start=1):
        info = meta.get(var.get("name"), {})
        typed = var[0]
        if enumerations and info.get("items") and typed.tag == "Integer":  # set with fmi2SetInteger all the same
            typed.tag = "Enumeration"
            typed.set("declaredType", info["type_name"])
            types[info["type_name"]] = info["items"]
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
    if types:  # FMI 2.0 order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
        after = root.find("UnitDefinitions") if root.find("UnitDefinitions") is not None else root.find("CoSimulation")
        type_definitions = ET.Element("TypeDefinitions")
        for type_name, items in types.items():
            simple = ET.SubElement(type_definitions, "SimpleType", name=type_name)
            enumeration = ET.SubElement(simple, "Enumeration")
            for item_name, value, description in items:
                ET.SubElement(enumeration, "Item", name=item_name, value=str(value), description=description)
        root.insert(list(root).index(after) + 1, type_definitions)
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
    return root.get("guid")


def _write_zip(path: Path, entries: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in entries.items():
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = 0o755 << 16 if name.endswith((".so", ".dll")) else 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, data)
