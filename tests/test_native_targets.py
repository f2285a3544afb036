"""The native controller cross-built: a win64 DLL run by a win64 C host under wine, an aarch64 Linux binary
run by an aarch64 C host under qemu-user, both against the building machine's binary over 2,000 steps of
one trajectory. Skipped, with the reason, where Debian's cross compilers or emulators are missing (.ci/run
installs them)."""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from hosmc.builder.native import build_native_controller, fmi_headers
from tests.conftest import ROOT

pytestmark = pytest.mark.integration

STEPS = 2000
OUTPUTS = ("u", "e", "sigma", "s_0", "s_1", "drive", "f_hat", "g_hat", "varsigma_hat")
HOST = ROOT / "tests" / "native" / "step_host.c"
TOOLS = {"win64": ("x86_64-w64-mingw32-gcc", "wine"), "aarch64-linux": ("aarch64-linux-gnu-gcc", "qemu-aarch64")}


def missing(target: str) -> str | None:
    lacking = [tool for tool in TOOLS[target] if shutil.which(tool) is None]
    return f"{', '.join(lacking)} not installed (Debian: gcc-mingw-w64-x86-64 wine64 / gcc-aarch64-linux-gnu " \
           f"qemu-user)" if lacking else None


@pytest.fixture(scope="module")
def cross(tmp_path_factory) -> dict:
    """The FMU with every binary these tools can build, unpacked, and the arguments of the step host."""
    folder = tmp_path_factory.mktemp("cross")
    targets = tuple(t for t in TOOLS if missing(t) is None)
    fmu = build_native_controller(folder / "ArbfnnHosmc.fmu", 2, targets)
    zipfile.ZipFile(fmu).extractall(folder / "unpacked")
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [md.guid, str(STEPS), str(vr["x[1]"]), str(vr["x[2]"]), *(str(vr[name]) for name in OUTPUTS)]
    return {"folder": folder, "unpacked": folder / "unpacked", "args": args, "fmu": fmu}


def host_run(command: list[str], env: dict | None = None) -> np.ndarray:
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, f"exit {done.returncode}: {done.stdout[-500:]} {done.stderr[-2000:]}"
    lines = done.stdout.splitlines()
    assert lines[-1] == "ok" and len(lines) == STEPS + 1, lines[-3:]
    return np.array([[float(v) for v in line.split()] for line in lines[:-1]])


@pytest.fixture(scope="module")
def reference(cross) -> np.ndarray:
    """The building machine's binary in the same host, under an empty environment."""
    exe = cross["folder"] / "host_linux"
    subprocess.run(["gcc", "-O1", "-o", str(exe), str(HOST), f"-I{fmi_headers()}", "-ldl", "-lm"], check=True)
    return host_run([str(exe), str(cross["unpacked"] / "binaries" / "linux64" / "ArbfnnHosmc.so"), *cross["args"]],
                    env={})


def close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) <= 1e-12 * np.maximum(1.0, np.abs(a))))


@pytest.mark.skipif(missing("win64") is not None, reason=missing("win64") or "")
def test_the_win64_dll_runs_under_wine_and_gives_the_linux_numbers(cross, reference):
    exe = cross["folder"] / "host.exe"
    subprocess.run(["x86_64-w64-mingw32-gcc", "-O1", "-o", str(exe), str(HOST), f"-I{fmi_headers()}"], check=True)
    dll = cross["unpacked"] / "binaries" / "win64" / "ArbfnnHosmc.dll"
    objdump = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(dll)], capture_output=True, text=True).stdout
    imported = sorted({line.split()[-1].lower() for line in objdump.splitlines() if "DLL Name:" in line})
    assert all(name in ("kernel32.dll", "msvcrt.dll") or name.startswith("api-ms-win-crt") for name in imported), \
        imported  # only the C run time and the kernel: nothing to install on the target
    env = dict(os.environ, WINEDEBUG="-all", WINEPREFIX=str(cross["folder"] / "wine"))
    got = host_run(["wine", str(exe), str(dll), *cross["args"]], env=env)
    assert close(reference, got), np.max(np.abs(reference - got))  # the C run time's libm: 6e-14 at most here


@pytest.mark.skipif(missing("aarch64-linux") is not None, reason=missing("aarch64-linux") or "")
def test_the_aarch64_binary_runs_under_qemu_and_gives_the_linux_numbers_bit_for_bit(cross, reference):
    exe = cross["folder"] / "host_arm"
    subprocess.run(["aarch64-linux-gnu-gcc", "-O1", "-o", str(exe), str(HOST), f"-I{fmi_headers()}", "-ldl", "-lm"],
                   check=True)
    binary = cross["unpacked"] / "binaries" / "aarch64-linux" / "ArbfnnHosmc.so"
    got = host_run(["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu", str(exe), str(binary), *cross["args"]])
    assert np.array_equal(reference, got)  # no fused multiply-add (hosmc_law.c's pragma), the same glibc libm


def test_the_fmu_names_each_binary_as_its_fmi_version_does(cross):
    names = zipfile.ZipFile(cross["fmu"]).namelist()
    assert "binaries/linux64/ArbfnnHosmc.so" in names
    for target, place in (("win64", "binaries/win64/ArbfnnHosmc.dll"),
                          ("aarch64-linux", "binaries/aarch64-linux/ArbfnnHosmc.so")):
        assert (place in names) == (missing(target) is None)


def test_the_fmi3_build_names_its_binaries_by_platform_tuple_and_cross_compiles(tmp_path):
    """FMI 3.0's platform tuples; each cross binary is a shared library of its target, exporting the fmi3 API."""
    targets = tuple(t for t in TOOLS if missing(t) is None)
    fmu = build_native_controller(tmp_path / "ArbfnnHosmc.fmu", 2, targets, fmi=3)
    archive = zipfile.ZipFile(fmu)
    names = archive.namelist()
    assert "binaries/x86_64-linux/ArbfnnHosmc.so" in names
    formats = {"win64": ("binaries/x86_64-windows/ArbfnnHosmc.dll", "x86_64-w64-mingw32-objdump", "-p"),
               "aarch64-linux": ("binaries/aarch64-linux/ArbfnnHosmc.so", "objdump", "-T")}
    for target, (place, objdump, option) in formats.items():
        assert (place in names) == (target in targets)
        if target not in targets or shutil.which(objdump) is None:
            continue
        data = archive.read(place)
        binary = tmp_path / place.split("/")[-1]
        binary.write_bytes(data)
        if target == "win64":
            assert data[:2] == b"MZ"
        else:  # ELF, 64-bit, machine 183: AArch64
            assert data[:5] == b"\x7fELF\x02" and int.from_bytes(data[18:20], "little") == 183
        dumped = subprocess.run([objdump, option, str(binary)], capture_output=True, text=True).stdout
        assert "fmi3DoStep" in dumped and "fmi2DoStep" not in dumped
