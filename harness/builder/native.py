"""The native FMUs: C models (fmu_src/native/, plant_fmu/native/, duffing_fmu/native/) behind the shared FMI
2.0 front (fmu_common/native/), each with its Python FMU's own interface.

One description for both implementations: the native FMU's modelDescription.xml is the Python FMU's (every
variable, value reference, type, unit, enumeration, start value, range and description), with its own GUID,
generation tool and FMI 2.0 `<SourceFiles>`; the C code's parameter table and value-reference map are
generated from the same tables (native_header.py and `vrs_header` here). The FMU carries its C sources (and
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
COMMON_SOURCES = ("hosmc_text.c", "fmi2_front.c")  # fmu_common/native/: every native FMU's
COMMON_HEADERS = ("hosmc_text.h", "hosmc_model.h", "hosmc_plant.h")
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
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
}


def _specs(name: str, n: int):
    if name == "ArbfnnHosmc":
        from hosmc.fmu_src.parameters import parameter_specs

        return parameter_specs(n)
    import importlib

    from hosmc.config.catalog import BUILTIN_FMUS

    return importlib.import_module(BUILTIN_FMUS[name].package + ".parameters").PARAMETERS


def model_sources(name: str) -> list[tuple[Path, str]]:
    """(file, name in sources/) of every C file and header a native FMU is compiled from, in compile order."""
    model = NATIVE_MODELS[name]
    common = ROOT / "fmu_common" / "native"
    return [(model.folder / f, f) for f in (*model.sources, *model.headers)] + \
        [(common / f, f) for f in (*COMMON_SOURCES, *COMMON_HEADERS)]


def compiled_sources(name: str) -> tuple[str, ...]:
    return (*NATIVE_MODELS[name].sources, *COMMON_SOURCES)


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


def vrs_header(model_description: str, specs, guid: str, identifier: str) -> str:
    """hosmc_vrs.h: each value reference's class (parameter, input, Real output, Boolean output), its index
    there (a parameter's in the table; the others in the model description's order), its FMI type and name."""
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
        types[vr] = {"Real": 0, "Integer": 1, "Enumeration": 1, "Boolean": 2, "String": 3}[v.type]
        names[vr] = f'"{v.name}"'
        if v.causality == "parameter":
            cls[vr], index[vr] = 1, params.index(v.name)
            continue
        kind = 2 if v.causality == "input" else 4 if v.type == "Boolean" else 3 if v.causality == "output" else 0
        if kind == 0 or (kind == 2 and v.type != "Real"):
            raise BuildError(f"the Python FMU's variable {v.name!r} has no place in the native FMU")
        cls[vr], index[vr] = kind, seen[kind]
        seen[kind] += 1
    rows = lambda values: ", ".join(str(x) for x in values)  # noqa: E731
    return "\n".join([
        "/* Generated by hosmc.builder.native from the Python FMU's model description: do not edit. */",
        "#ifndef HOSMC_VRS_H", "#define HOSMC_VRS_H", "",
        f'#define HOSMC_GUID "{guid}"', f'#define HOSMC_MODEL_IDENTIFIER "{identifier}"',
        f"#define HOSMC_NVRS {count}", f"#define HOSMC_NINPUTS {seen[2]}", f"#define HOSMC_NOUTPUTS {seen[3]}",
        f"#define HOSMC_NFLAGS {seen[4]}",
        "enum { VR_PARAM = 1, VR_INPUT, VR_OUTPUT, VR_FLAG };",
        f"static const unsigned char hosmc_vr_class[HOSMC_NVRS] = {{{rows(cls)}}};",
        f"static const unsigned short hosmc_vr_index[HOSMC_NVRS] = {{{rows(index)}}};",
        "/* 0 Real, 1 Integer (an Enumeration too), 2 Boolean, 3 String */",
        f"static const unsigned char hosmc_vr_type[HOSMC_NVRS] = {{{rows(types)}}};",
        f"static const char *const hosmc_vr_names[HOSMC_NVRS] = {{{', '.join(names)}}};",
        f"/* the parameter enumerators are those of hosmc_params.h: {c_name(params[0])} ... */", "", "#endif", ""])


def native_description(python_description: str, guid: str, sources: tuple[str, ...]) -> str:
    """The Python FMU's model description with the native FMU's GUID, generation tool and source files."""
    text = re.sub(r'guid="[^"]*"', f'guid="{guid}"', python_description, count=1)
    text = re.sub(r'generationTool="[^"]*"', f'generationTool="{GENERATION_TOOL}"', text, count=1)
    files = "".join(f'\n\t\t\t<File name="{name}"/>' for name in sources)
    text, found = re.subn(r"(<CoSimulation\b[^>]*?)\s*/>",
                          lambda m: f"{m.group(1)}>\n\t\t<SourceFiles>{files}\n\t\t</SourceFiles>\n\t</CoSimulation>",
                          text, count=1)
    if not found:
        raise BuildError("the Python FMU's model description has no empty <CoSimulation/> element to extend")
    return text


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


def native_digest(name: str, n: int = 2) -> str:
    """What a native FMU is made from: its C sources, its generated table and the Python FMU's build (whose
    model description it shares)."""
    import hashlib

    from hosmc.builder.package import _SOURCES, _digest

    python = _digest(*_SOURCES[name][::2], {"n": n} if name == "ArbfnnHosmc" else {}, True)[1]
    data = b"".join(path.read_bytes() for path, _ in model_sources(name))
    return hashlib.sha256(data + parameter_header(name, n).encode() + python.encode()).hexdigest()[:16]


def is_current_native(fmu: Path, name: str, n: int = 2) -> bool:
    try:
        with zipfile.ZipFile(fmu) as archive:
            recorded = archive.read("sources/hosmc_build.txt").decode().split("digest=")[1].strip()
            return recorded == native_digest(name, n)
    except (OSError, KeyError, IndexError, zipfile.BadZipFile):
        return False


def build_native_controller(dest: Path, n: int = 2, targets: tuple[str, ...] = ("host",)) -> Path:
    """ArbfnnHosmc.fmu for system order n, native (see build_native)."""
    return build_native("ArbfnnHosmc", dest, n, targets)


def build_native(name: str, dest: Path, n: int = 2, targets: tuple[str, ...] = ("host",)) -> Path:
    """A built-in FMU (NATIVE_MODELS), native FMI 2.0 co-simulation, at dest, with a binary for the building
    machine and for each cross `target` (TARGETS); n: the controller's system order."""
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:
        raise BuildError(f"no target {unknown[0]!r}: one of {', '.join(TARGETS)}")
    if name not in NATIVE_MODELS:
        raise BuildError(f"{name} has no native build: one of {', '.join(NATIVE_MODELS)}")
    from hosmc.builder.package import binary_folder, build_controller, build_plant

    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix="hosmc_native_") as tmp:
        python_fmu = build_controller(Path(tmp) / "python", n) if name == "ArbfnnHosmc" else \
            build_plant(Path(tmp) / "python", name)
        with zipfile.ZipFile(python_fmu) as archive:
            python_description = archive.read("modelDescription.xml").decode("utf-8")
        guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"hosmc-native:{python_description}"))
        sources = Path(tmp) / "sources"
        sources.mkdir()
        for path, place in model_sources(name):
            shutil.copy(path, sources / place)
        for header in FMI2_HEADERS:
            shutil.copy(fmi_headers() / header, sources / header)
        (sources / "hosmc_params.h").write_text(parameter_header(name, n), encoding="utf-8")
        specs = _specs(name, n)
        (sources / "hosmc_vrs.h").write_text(vrs_header(python_description, specs, guid, name), encoding="utf-8")
        (sources / "hosmc_build.txt").write_text(f"# what hosmc built this FMU from (not a source file)\nn={n}\n"
                                                 f"digest={native_digest(name, n)}\n", encoding="utf-8")
        binaries = {}
        for target in dict.fromkeys(("host", *targets)):  # the building machine's binary always
            place = TARGETS[target][1].format(folder=binary_folder(2), identifier=name)
            binaries[place] = compile_native(sources, Path(tmp) / f"{target}-{Path(place).name}", target,
                                             compiled_sources(name))
        dest.parent.mkdir(parents=True, exist_ok=True)
        partial = dest.with_name(f".{dest.name}.{os.getpid()}.partial")  # two processes may build at once
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", native_description(python_description, guid,
                                                                        compiled_sources(name)))
            for place, binary in binaries.items():
                archive.write(binary, place)
            for path in sorted(sources.iterdir()):
                archive.write(path, f"sources/{path.name}")
        os.replace(partial, dest)
    return dest
