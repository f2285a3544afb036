"""The native FMUs: C models (fmu_src/native/, plant_fmu/native/, duffing_fmu/native/) behind the same FMI 2.0
and FMI 3.0 fronts as the Python FMUs (fmu_common/binary/: fmi2_front.c, fmi3_front.c, hosmc_instances.c), over
the native back end (fmu_common/native/native_backend.c), each with its Python FMU's own interface.

One description for both implementations: the native FMU's modelDescription.xml is the Python FMU's of the
same FMI version (every variable, value reference, type, unit, enumeration, start value, range and
description), with its own GUID or instantiation token, its generation tool, and its sources named (FMI 2.0
`<SourceFiles>`, FMI 3.0 `sources/buildDescription.xml`); the C code's parameter table and value-reference map
are generated from the same tables (native_header.py and `vrs_header` here). The FMU carries its C sources (and
the FMI headers they include) beside a binary for the building machine, so that an importer can compile it
for its own target.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from hosmc.builder.native_header import NATIVE_SOURCES, c_name, params_header, table_header
from hosmc.errors import BuildError

ROOT = NATIVE_SOURCES.parents[1]
# every native FMU's shared files: (folder under fmu_common/, files); the front is fmi{2,3}_front.c
COMMON_SOURCES = (("native", ("hosmc_text.c", "native_backend.c")), ("binary", ("hosmc_instances.c",)))
COMMON_HEADERS = (("native", ("hosmc_text.h", "hosmc_model.h", "hosmc_plant.h", "hosmc_parameters_model.h")),
                  ("binary", ("hosmc_front.h", "hosmc_backend.h", "hosmc_binding.h")))
FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
GENERATION_TOOL = "hosmc native (C)"


@dataclass(frozen=True)
class NativeModel:
    """A built-in FMU's native build: where its C model lives and what it is made of."""

    folder: Path
    sources: tuple[str, ...]
    headers: tuple[str, ...]


NATIVE_MODELS = {
    "ArbfnnHosmc": NativeModel(ROOT / "fmu_src" / "native", ("hosmc_law.c", "hosmc_check.c", "controller_model.c"),
                               ("hosmc_law.h",)),
    "CartPole": NativeModel(ROOT / "plant_fmu" / "native", ("cart_pole_model.c",), ()),
    "Duffing": NativeModel(ROOT / "duffing_fmu" / "native", ("duffing_model.c",), ()),
    "SignalSource": NativeModel(ROOT / "signal_fmu" / "native", ("signal_model.c",), ()),  # n: its outputs
}
SIGNAL = ("hosmc.signal_fmu", "signal_slave", "SignalSource")


def _specs(name: str, n: int):
    if name == "ArbfnnHosmc":
        from hosmc.fmu_src.parameters import parameter_specs

        return parameter_specs(n)
    if name == "SignalSource":
        from hosmc.signal_fmu.signal_slave import PARAMETERS

        return PARAMETERS
    import importlib

    from hosmc.config.catalog import BUILTIN_FMUS

    return importlib.import_module(BUILTIN_FMUS[name].package + ".parameters").PARAMETERS


def model_sources(name: str, fmi: int = 2) -> list[tuple[Path, str]]:
    """(file, name in sources/) of every C file and header a native FMU is compiled from, in compile order."""
    model = NATIVE_MODELS[name]
    common = ROOT / "fmu_common"
    return [(model.folder / f, f) for f in (*model.sources, *model.headers)] + \
        [(common / folder / f, f) for folder, files in (*COMMON_SOURCES, *COMMON_HEADERS) for f in files] + \
        [(common / "binary" / f"fmi{fmi}_front.c", f"fmi{fmi}_front.c")]


def compiled_sources(name: str, fmi: int = 2) -> tuple[str, ...]:
    return (*NATIVE_MODELS[name].sources, *(f for _, files in COMMON_SOURCES for f in files), f"fmi{fmi}_front.c")


def parameter_header(name: str, n: int) -> str:
    return params_header(n) if name == "ArbfnnHosmc" else table_header(_specs(name, 2))
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fvisibility=hidden", "-Wall", "-Wextra")
# --target: (compiler, where the binary goes in the FMU, extra flags, the Debian package of the compiler).
# FMI 2.0 names win64 and linux64 but no aarch64 Linux folder: such a binary goes into aarch64-linux, the
# FMI 3.0 platform tuple (an FMI 2.0 importer on aarch64 that looks in linux64 only, as fmpy does, builds
# the binary from the FMU's sources instead, or takes an FMU built on the target).
TARGETS = {
    "host": (None, "binaries/{folder}/{identifier}.so", ("-fPIC",), None),
    "win64": ("x86_64-w64-mingw32-gcc", "binaries/win64/{identifier}.dll",
              ("-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc"), "gcc-mingw-w64-x86-64"),
    "aarch64-linux": ("aarch64-linux-gnu-gcc", "binaries/aarch64-linux/{identifier}.so", ("-fPIC",),
                      "gcc-aarch64-linux-gnu"),
}


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def vrs_header(model_description: str, specs, guid: str, identifier: str, time_vr: int | None = None) -> str:
    """hosmc_vrs.h: the FMU's identity for the fronts (no resources read; FMI 3.0's `time`), and each value
    reference's class (parameter, input, Real output, Boolean output), its index there (a parameter's in the
    table; the others in the model description's order), its type, name and FMI 3.0 extent (arrays: fmu_common/
    arrays.py, as the Python FMU's adapter reads them). `model_description`: the Python FMU's FMI 2.0 one."""
    from hosmc.fmu_common.arrays import extents

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "modelDescription.xml"
        path.write_text(model_description, encoding="utf-8")
        from fmpy import read_model_description

        variables = read_model_description(str(path), validate=False).modelVariables
    params = [s.name for s in specs]
    count = max(v.valueReference for v in variables) + 1
    cls, index, types, names = [0] * count, [0] * count, [0] * count, ['""'] * count
    seen = {2: 0, 3: 0, 4: 0}
    for v in sorted(variables, key=lambda v: v.valueReference):
        vr = v.valueReference
        types[vr] = {"Real": 0, "Integer": 1, "Enumeration": 4, "Boolean": 2, "String": 3}[v.type]
        names[vr] = f'"{v.name}"'
        if v.causality == "parameter":
            cls[vr], index[vr] = 1, params.index(v.name)
            continue
        kind = 2 if v.causality == "input" else 4 if v.type == "Boolean" else 3 if v.causality == "output" else 0
        if kind == 0 or (kind == 2 and v.type != "Real"):
            raise BuildError(f"the Python FMU's variable {v.name!r} has no place in the native FMU")
        cls[vr], index[vr] = kind, seen[kind]
        seen[kind] += 1
    signature = lambda v: ("Integer" if v.type == "Enumeration" else v.type, v.causality, v.variability)  # noqa: E731
    extent = list(extents([(v.valueReference, v.name, signature(v)) for v in variables]))
    extent += [0] * (count - len(extent))
    rows = lambda values: ", ".join(str(x) for x in values)  # noqa: E731
    return "\n".join([
        "/* Generated by hosmc.builder.native from the Python FMU's model description: do not edit. */",
        "#ifndef HOSMC_VRS_H", "#define HOSMC_VRS_H", "",
        f'#define HOSMC_GUID "{guid}"', f'#define HOSMC_MODEL_IDENTIFIER "{identifier}"',
        "#define HOSMC_NO_RESOURCES 1 /* the fronts read no resource location: a native model needs none */",
        *([f"#define HOSMC_TIME_VR {time_vr}u /* FMI 3.0's independent variable */"] if time_vr is not None else []),
        f"#define HOSMC_NVRS {count}", f"#define HOSMC_NINPUTS {seen[2]}", f"#define HOSMC_NOUTPUTS {seen[3]}",
        f"#define HOSMC_NFLAGS {seen[4]}",
        "enum { VR_PARAM = 1, VR_INPUT, VR_OUTPUT, VR_FLAG };",
        f"static const unsigned char hosmc_vr_class[HOSMC_NVRS] = {{{rows(cls)}}};",
        f"static const unsigned short hosmc_vr_index[HOSMC_NVRS] = {{{rows(index)}}};",
        "/* 0 Real, 1 Integer, 2 Boolean, 3 String, 4 Enumeration */",
        f"static const unsigned char hosmc_vr_type[HOSMC_NVRS] = {{{rows(types)}}};",
        f"static const char *const hosmc_vr_names[HOSMC_NVRS] = {{{', '.join(names)}}};",
        "/* FMI 3.0: the values each value reference moves (1 a scalar, k an array's head, 0 an element or none) */",
        f"static const unsigned hosmc_vr_extent[HOSMC_NVRS] = {{{rows(extent)}}};",
        f"/* the parameter enumerators are those of hosmc_params.h: {c_name(params[0])} ... */", "", "#endif", ""])


def native_description(python_description: str, guid: str, sources: tuple[str, ...], fmi: int = 2) -> str:
    """The Python FMU's model description with the native FMU's GUID (FMI 3.0: instantiation token), generation
    tool and, for FMI 2.0, its source files (FMI 3.0 names them in sources/buildDescription.xml)."""
    token = "guid" if fmi == 2 else "instantiationToken"
    text = re.sub(rf'{token}="[^"]*"', f'{token}="{guid}"', python_description, count=1)
    text = re.sub(r'generationTool="[^"]*"', f'generationTool="{GENERATION_TOOL}"', text, count=1)
    if fmi == 3:
        return text
    files = "".join(f'\n\t\t\t<File name="{name}"/>' for name in sources)
    text, found = re.subn(r"(<CoSimulation\b[^>]*?)\s*/>",
                          lambda m: f"{m.group(1)}>\n\t\t<SourceFiles>{files}\n\t\t</SourceFiles>\n\t</CoSimulation>",
                          text, count=1)
    if not found:
        raise BuildError("the Python FMU's model description has no empty <CoSimulation/> element to extend")
    return text


def build_description(identifier: str, sources: tuple[str, ...]) -> str:
    """FMI 3.0's sources/buildDescription.xml: one build configuration, every C file, no definitions needed."""
    files = "".join(f'\n\t\t\t<SourceFile name="{name}"/>' for name in sources)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'\t<BuildConfiguration modelIdentifier="{identifier}" description="C99; link with libm">\n'
            f'\t\t<SourceFileSet language="C99">{files}\n\t\t</SourceFileSet>\n'
            '\t\t<Library name="m" description="the C math library (libm)"/>\n'
            '\t</BuildConfiguration>\n</fmiBuildDescription>\n')


def compile_native(sources: Path, out: Path, target: str = "host", files: tuple[str, ...] = ()) -> Path:
    """The FMU's binary for `target` from its sources folder alone (what an importer does with them)."""
    compiler, _, extra, package = TARGETS[target]
    cc = shutil.which(compiler) if compiler else shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        raise BuildError(f"no C compiler for --target {target} on PATH" +
                         (f" ({compiler}: apt-get install {package})" if package else " (gcc or cc)"))
    cmd = [cc, *CFLAGS, "-shared", "-o", str(out), *[str(sources / s) for s in files], f"-I{sources}", *extra,
           "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise BuildError(f"compiling the native FMU failed:\n{' '.join(cmd)}\n{done.stderr}")
    return out


def native_digest(name: str, n: int = 2, fmi: int = 2, enumerations: bool = True) -> str:
    """What a native FMU is made from: its C sources, its generated table and the Python FMU's build (whose
    model description it shares)."""
    import hashlib

    from hosmc.builder.package import _SOURCES, _digest

    package, _, class_name = SIGNAL if name == "SignalSource" else _SOURCES[name]
    args = {"n": n} if name == "ArbfnnHosmc" else {"outputs": n} if name == "SignalSource" else {}
    python = _digest(package, class_name, args, True, enumerations)[1]
    data = b"".join(path.read_bytes() for path, _ in model_sources(name, fmi))
    return hashlib.sha256(data + parameter_header(name, n).encode() + python.encode() + bytes([fmi])).hexdigest()[:16]


def is_current_native(fmu: Path, name: str, n: int = 2, fmi: int = 2, enumerations: bool = True) -> bool:
    try:
        with zipfile.ZipFile(fmu) as archive:
            recorded = archive.read("sources/hosmc_build.txt").decode().split("digest=")[1].strip()
            return recorded == native_digest(name, n, fmi, enumerations)
    except (OSError, KeyError, IndexError, zipfile.BadZipFile):
        return False


def build_native_controller(dest: Path, n: int = 2, targets: tuple[str, ...] = ("host",), fmi: int = 2) -> Path:
    """ArbfnnHosmc.fmu for system order n, native (see build_native)."""
    return build_native("ArbfnnHosmc", dest, n, targets, fmi)


def target_place(target: str, fmi: int, identifier: str) -> str:
    """Where a target's binary goes in the FMU: FMI 2.0's folder names (linux64, win64; aarch64-linux, FMI 3.0's
    tuple, where FMI 2.0 has no name), or FMI 3.0's platform tuples (x86_64-linux, x86_64-windows, ...)."""
    from hosmc.builder.package import binary_folder

    place = TARGETS[target][1].format(folder=binary_folder(fmi), identifier=identifier)
    return place.replace("binaries/win64/", "binaries/x86_64-windows/") if fmi == 3 else place


def build_native(name: str, dest: Path, n: int = 2, targets: tuple[str, ...] = ("host",), fmi: int = 2,
                 enumerations: bool = True) -> Path:
    """A built-in FMU (NATIVE_MODELS), native FMI 2.0 or 3.0 co-simulation, at dest, with a binary for the
    building machine and for each cross `target` (TARGETS); n: the controller's system order (the signal
    source's outputs); `enumerations=False`: the controller's `law` an Integer, as its Python build for libcosim."""
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:
        raise BuildError(f"no target {unknown[0]!r}: one of {', '.join(TARGETS)}")
    if name not in NATIVE_MODELS:
        raise BuildError(f"{name} has no native build: one of {', '.join(NATIVE_MODELS)}")
    from hosmc.builder.fmi3_description import time_value_reference
    from hosmc.builder.package import build_controller, build_package, build_plant, check_fmi

    check_fmi(fmi)
    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix="hosmc_native_") as tmp:
        def python_description(version: int) -> str:
            folder = Path(tmp) / f"python{version}"
            if name == "SignalSource":
                fmu = build_package(*SIGNAL, folder / f"{name}.fmu", {"outputs": n}, fmi=version)
            else:
                fmu = build_controller(folder, n, enumerations, fmi=version) if name == "ArbfnnHosmc" else \
                    build_plant(folder, name, version)
            with zipfile.ZipFile(fmu) as archive:
                return archive.read("modelDescription.xml").decode("utf-8")

        fmi2_description = python_description(2)  # the value references (FMI 3.0 keeps them)
        description = fmi2_description if fmi == 2 else python_description(3)
        guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"hosmc-native:{description}"))
        sources = Path(tmp) / "sources"
        sources.mkdir()
        for path, place in model_sources(name, fmi):
            shutil.copy(path, sources / place)
        for header in FMI_HEADERS[fmi]:
            shutil.copy(fmi_headers() / header, sources / header)
        (sources / "hosmc_params.h").write_text(parameter_header(name, n), encoding="utf-8")
        time_vr = time_value_reference(fmi2_description.encode()) if fmi == 3 else None
        (sources / "hosmc_vrs.h").write_text(vrs_header(fmi2_description, _specs(name, n), guid, name, time_vr),
                                             encoding="utf-8")
        (sources / "hosmc_build.txt").write_text(f"# what hosmc built this FMU from (not a source file)\nn={n}\n"
                                                 f"fmi={fmi}\ndigest={native_digest(name, n, fmi, enumerations)}\n",
                                                 encoding="utf-8")
        if fmi == 3:
            (sources / "buildDescription.xml").write_text(build_description(name, compiled_sources(name, fmi)),
                                                          encoding="utf-8")
        binaries = {}
        for target in dict.fromkeys(("host", *targets)):  # the building machine's binary always
            place = target_place(target, fmi, name)
            binaries[place] = compile_native(sources, Path(tmp) / f"{target}-{Path(place).name}", target,
                                             compiled_sources(name, fmi))
        dest.parent.mkdir(parents=True, exist_ok=True)
        partial = dest.with_name(f".{dest.name}.{os.getpid()}.partial")  # two processes may build at once
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", native_description(description, guid,
                                                                        compiled_sources(name, fmi), fmi))
            for place, binary in binaries.items():
                archive.write(binary, place)
            for path in sorted(sources.iterdir()):
                archive.write(path, f"sources/{path.name}")
        os.replace(partial, dest)
    return dest
