"""Other hosts than our master: a C program with an empty environment, and fmpy's command line, repeated
(every process exits with status 0: no exit-time abort, the defect pythonfmu's own binary had)."""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pandas as pd
import pytest
from fmpy import read_model_description

from tests.conftest import ROOT, opened


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to build the C host (and the FMU binary)")
    exe = tmp_path_factory.mktemp("c_host") / "c_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-O1", "-o", str(exe), str(ROOT / "tests" / "native" / "c_host.c"), f"-I{headers}",
                    "-ldl"], check=True)
    return exe


def test_a_c_host_gets_fmi2error_and_the_message_for_a_nan_input(c_host, controller_fmu, tmp_path):
    """The binary's direct step in a non-Python host: the refused step's status and its logged message; then
    the host exits without freeing the instance, which used to abort the process at exit."""
    unpacked = tmp_path / "fmu"
    zipfile.ZipFile(controller_fmu).extractall(unpacked)
    md = read_model_description(str(controller_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(c_host), str(unpacked / "binaries" / "linux64" / "ArbfnnHosmc.so"),
            (unpacked / "resources").as_uri(), md.guid, "3", str(vr["u"]), f"{vr['x[1]']}=nan"]
    for _ in range(5):  # the host exits at once, with the instance alive: no exit-time abort (it was intermittent)
        done = subprocess.run(args, env={}, capture_output=True, text=True, timeout=60)
        assert done.returncode == 4 and "returned 3" in done.stderr, done.stderr  # fmi2Error (3) from fmi2DoStep
        assert "[3] c_host: c_host: at t = 0 s: x[1] = nan: input is not finite" in done.stderr


@pytest.mark.parametrize("unload", [True, False])
def test_controller_fmu_steps_in_a_c_host_with_an_empty_environment(c_host, controller_fmu, tmp_path, unload):
    unpacked = tmp_path / "fmu"
    zipfile.ZipFile(controller_fmu).extractall(unpacked)
    md = read_model_description(str(controller_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(c_host), str(unpacked / "binaries" / "linux64" / "ArbfnnHosmc.so"),
            (unpacked / "resources").as_uri(), md.guid, "20", str(vr["u"]), f"{vr['x[1]']}=0.1",
            f"{vr['x[2]']}=-0.2"] + ([] if unload else ["--no-unload"])
    for _ in range(3):  # the exit-time abort was intermittent: repeat
        done = subprocess.run(args, env={}, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
    in_c = [float(line) for line in done.stdout.split()]
    with opened(controller_fmu) as slave:
        slave.set_real([slave.vr("x[1]"), slave.vr("x[2]")], [0.1, -0.2])
        in_fmpy = []
        for k in range(20):
            slave.step(k * 1e-3, 1e-3)
            in_fmpy.append(slave.read()[slave.outputs.index("u")])
    assert in_c == in_fmpy  # bit for bit: the same law, the same interpreter


def test_repeated_fmpy_cli_runs_exit_cleanly(controller_fmu, plant_fmu, tmp_path):
    for k in range(20):
        out = tmp_path / f"run{k}.csv"
        if k % 2:
            cmd = ["simulate", str(plant_fmu), "--stop-time", "0.2", "--output-file", str(out)]
        else:
            cmd = ["simulate", str(controller_fmu), "--input-file", str(ROOT / "fmu_src" / "example_input.csv"),
                   "--stop-time", "0.2", "--output-file", str(out)]
        done = subprocess.run([sys.executable, "-m", "fmpy.cli", *cmd], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, f"run {k}: {done.stderr}"
        assert np.isfinite(pd.read_csv(out).select_dtypes("number").to_numpy()).all()


def test_plant_fmu_from_the_fmpy_command_line_with_an_input_file(plant_fmu, tmp_path):
    inputs = tmp_path / "force.csv"
    inputs.write_text("time,F,tau_d,F_d\n0,0,0,0\n0.5,0,0,0\n0.5,2,0,0\n1,2,0,0\n")
    out = tmp_path / "out.csv"
    done = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(plant_fmu), "--input-file",
                           str(inputs), "--stop-time", "1", "--output-file", str(out), "--output-interval", "0.001"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    result = pd.read_csv(out)
    with opened(plant_fmu) as slave:
        thetas = []
        for k in range(1000):
            t = k * 1e-3
            slave.set_real([slave.vr("F")], [2.0 if t >= 0.5 else 0.0])
            slave.step(t, 1e-3)
            thetas.append(slave.read()[slave.outputs.index("theta")])
    assert np.max(np.abs(result["theta"].to_numpy()[1:] - np.array(thetas))) < 1e-12
