"""The native FMUs against the Python ones, as hosts see them: closed loops over every law and
variant (T1-T4, the matched contenders, Duffing), `hosmc reproduce --native`, fmpy's validation, a binary
rebuilt from the FMU's own sources by fmpy, and the refusals (each in a process of its own, so that a crash
shows as a signal), worded alike by both FMUs."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hosmc.config.scenario import BUILTIN_DIR, load_scenario
from hosmc.runner import run_scenario
from hosmc.studies.compare import table_runs
from hosmc.studies.matched import CONTENDERS
from hosmc.studies.metrics import scored
from hosmc.studies.sweep import apply
from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def native(scenario):
    """Every built-in FMU of the scenario native: controller and plant."""
    return replace(scenario, fmus=tuple(replace(f, implementation="native") for f in scenario.fmus))


def closed_loops() -> list[tuple[str, object]]:
    cases = [(f"{r['scenario']} {r.get('law_name', '')}", r) for r in table_runs()]
    cases += [(f"T1 {name}", {"run": 0, "sample": 0, "seed": 0, "scenario": f"T1_{base}",
                              **{f"controller.{k}": v for k, v in settings.items()}})
              for name, (base, settings, _) in CONTENDERS.items()]
    return cases + [(name, name) for name in ("duffing_arbfnn", "duffing_tuned")]


def _closed_loop_differences(case, fmu_dir: str) -> dict:
    """One case run with both Python FMUs and with both native ones (in a worker process): the largest
    difference of each column, and each metric's relative difference."""
    scenario = load_scenario(case) if isinstance(case, str) else apply(case, BUILTIN_DIR)
    python, c = run_scenario(scenario, Path(fmu_dir)), run_scenario(native(scenario), Path(fmu_dir))
    columns = {k: float(np.max(np.abs(python.frame[k].to_numpy(float) - c.frame[k].to_numpy(float))))
               for k in python.frame if k != "time"} if list(c.frame) == list(python.frame) else {}
    expected, got = scored(python.frame, scenario.metrics), scored(c.frame, scenario.metrics)
    metrics = {k: abs(got[k] - v) / max(abs(v), 1e-300) for k, v in expected.items()
               if isinstance(v, float) and math.isfinite(v)}
    return {"completed": python.completed and c.completed, "same_columns": list(c.frame) == list(python.frame),
            "columns": columns, "metrics": metrics}


@pytest.fixture(scope="module")
def closed_loop_differences(fmu_dir) -> dict:
    """Every closed loop of closed_loops(), two at a time (the machine's two cores)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from hosmc.runner import builtin_fmu_path

    for name in ("ArbfnnHosmc", "CartPole", "Duffing"):  # built once here, not by two workers at once
        builtin_fmu_path(fmu_dir, name, 2)
        builtin_fmu_path(fmu_dir, name, 2, fmi=2, implementation="native")
    cases = closed_loops()
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        found = pool.map(_closed_loop_differences, [case for _, case in cases], [str(fmu_dir)] * len(cases))
        return dict(zip([label for label, _ in cases], found))


@pytest.mark.parametrize("label", [c[0] for c in closed_loops()])
def test_a_closed_loop_of_native_fmus_is_the_python_one(closed_loop_differences, label):
    """Native controller and native plant against both Python FMUs. Every law is continuous to the precision
    asked (1e-9 on every column, 1e-6 on the metrics): the switching laws' signs never flip here (DROSMC's run
    is bit for bit the Python one); the ARBFNN laws differ where numpy sums through BLAS (3e-13 at most,
    measured)."""
    found = closed_loop_differences[label]
    assert found["completed"] and found["same_columns"] and found["columns"]
    assert max(found["columns"].values()) <= 1e-9, found["columns"]
    assert max(found["metrics"].values()) <= 1e-6, found["metrics"]


def in_fmi3(scenario):
    return replace(scenario, fmus=tuple(replace(f, fmi=3) for f in scenario.fmus))


@pytest.mark.parametrize("case", ["T1_arbfnn", "T3_drsmc", "T4_pid", "duffing_tuned"])
def test_an_fmi3_closed_loop_of_native_fmus_is_the_python_one_and_the_fmi2_one(fmu_dir, case):
    """The FMI 3.0 native FMUs (the same fronts as the Python FMI 3.0 FMUs, over the native back end) against
    the Python FMI 3.0 FMUs, and against the native FMI 2.0 run: the same numbers."""
    scenario = in_fmi3(load_scenario(case))
    python, c = run_scenario(scenario, fmu_dir), run_scenario(native(scenario), fmu_dir)
    fmi2 = run_scenario(native(load_scenario(case)), fmu_dir)
    assert python.completed and c.completed and list(c.frame) == list(python.frame) == list(fmi2.frame)
    worst = max(float(np.max(np.abs(python.frame[k].to_numpy(float) - c.frame[k].to_numpy(float))))
                for k in python.frame)
    assert worst <= 1e-9
    assert c.frame.equals(fmi2.frame)  # one C model, whichever front


def test_reproduce_native_prints_the_python_tables(fmu_dir, tmp_path):
    procs = [subprocess.Popen([sys.executable, "-m", "hosmc", "reproduce", "--out", str(tmp_path / name),
                               "--fmu-dir", str(fmu_dir), "--no-plots", *flags], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT)
             for name, flags in (("python", []), ("native", ["--native"]))]  # both at once: two cores
    runs = [subprocess.CompletedProcess(p.args, 0, *p.communicate(timeout=600)) for p in procs]
    for proc, done in zip(procs, runs):
        assert proc.returncode == 0, done.stderr
    strip = lambda text: [line for line in text.splitlines() if not line.startswith("wrote ")]  # noqa: E731
    assert strip(runs[0].stdout) == strip(runs[1].stdout)
    assert "native" in runs[1].stderr or (fmu_dir / "native" / "ArbfnnHosmc.fmu").exists()


def native_build(fmu_dir: Path, name: str) -> Path:
    from hosmc.runner import builtin_fmu_path

    return builtin_fmu_path(fmu_dir, name, 2, fmi=2, implementation="native")  # rebuilt when stale


@pytest.fixture(scope="module")
def native_fmu(fmu_dir) -> Path:
    return native_build(fmu_dir, "ArbfnnHosmc")


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", ["ArbfnnHosmc", "CartPole", "Duffing"])
def test_each_native_fmu_has_its_python_fmus_interface_and_validates(fmu_dir, name, fmi):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from hosmc.runner import builtin_fmu_path

    native_fmu = builtin_fmu_path(fmu_dir, name, 2, fmi=fmi, implementation="native")
    python_fmu = builtin_fmu_path(fmu_dir, name, 2, fmi=fmi)
    assert validate_fmu(str(native_fmu)) == []
    ours, theirs = read_model_description(str(native_fmu)), read_model_description(str(python_fmu))
    fields = ("name", "valueReference", "type", "causality", "variability", "initial", "unit", "start", "min", "max",
              "description", "declaredType", "dimensions")
    row = lambda v: tuple(str(getattr(v, f, None)) for f in fields)  # noqa: E731
    assert [row(v) for v in ours.modelVariables] == [row(v) for v in theirs.modelVariables]
    assert ours.guid != theirs.guid and ours.generationTool.startswith("hosmc native")
    with zipfile.ZipFile(native_fmu) as archive:
        names = archive.namelist()
    folder = "linux64" if fmi == 2 else "x86_64-linux"
    assert f"binaries/{folder}/{name}.so" in names and not any(n.startswith("resources/") for n in names)
    assert {f"sources/{s}" for s in (f"fmi{fmi}_front.c", "hosmc_instances.c", "native_backend.c", "hosmc_text.c",
                                     "hosmc_params.h", "hosmc_vrs.h")} <= set(names)
    assert ("sources/buildDescription.xml" in names) == (fmi == 3)


def test_the_binary_links_only_libc_and_libm_and_exports_only_fmi2(native_fmu, tmp_path):
    with zipfile.ZipFile(native_fmu) as archive:
        binary = tmp_path / "b.so"
        binary.write_bytes(archive.read("binaries/linux64/ArbfnnHosmc.so"))
    needed = subprocess.run(["objdump", "-p", str(binary)], capture_output=True, text=True, check=True).stdout
    libraries = sorted(line.split()[1] for line in needed.splitlines() if line.strip().startswith("NEEDED"))
    assert libraries == ["libc.so.6", "libm.so.6"]
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                             check=True).stdout.split()
    exported = [s for s in symbols if s.startswith(("fmi", "hosmc", "probe"))]
    assert exported and all(s.startswith("fmi2") for s in exported)


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpy_rebuilds_the_binary_from_the_sources_alone_and_gets_the_same_numbers(fmu_dir, tmp_path, fmi):
    """fmpy's build_platform_binary (CMake, the model description's <SourceFiles> or FMI 3.0's
    buildDescription.xml, its own FMI headers) on the FMU with its binary taken out: the rebuilt binary gives the
    shipped one's numbers, bit for bit."""
    from fmpy import simulate_fmu
    from fmpy.build import build_platform_binary

    from hosmc.runner import builtin_fmu_path

    fmu = builtin_fmu_path(fmu_dir, "ArbfnnHosmc", 2, fmi=fmi, implementation="native")
    unzipped = tmp_path / "unzipped"
    with zipfile.ZipFile(fmu) as archive:
        for info in archive.infolist():
            if not info.filename.startswith("binaries/"):
                archive.extract(info, unzipped)
    (tmp_path / "build").mkdir()
    build_platform_binary(unzipped, build_dir=tmp_path / "build")
    folder = "linux64" if fmi == 2 else "x86_64-linux"
    assert (unzipped / "binaries" / folder / "ArbfnnHosmc.so").is_file()
    start = {"x[1]": 0.1, "x[2]": -0.2, "yd[3]": 0.5} if fmi == 2 else {"x": [0.1, -0.2], "yd": [0.0, 0.0, 0.5]}
    before = simulate_fmu(str(fmu), stop_time=0.2, output_interval=0.001, start_values=start)
    after = simulate_fmu(str(unzipped), stop_time=0.2, output_interval=0.001, start_values=start)
    assert before.dtype.names == after.dtype.names and len(before) == 201
    assert np.abs(before["u"]).max() > 1.0
    for name in before.dtype.names:
        assert np.array_equal(before[name], after[name]), name


PROBE = r'''
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, calloc, free
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE

path, case = sys.argv[1], sys.argv[2]
md = read_model_description(path)
identifier = md.coSimulation.modelIdentifier
vr = {v.name: v.valueReference for v in md.modelVariables}
messages = []
def logger(env, name, status, category, message):
    messages.append(message.decode())
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=identifier, instanceName="ctl")
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(logger)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
slave.instantiate(callbacks=callbacks, loggingOn=True)
def status(call, *args):
    try:
        call(*args)
        return 0
    except Exception as err:
        return getattr(err, "status", -1)
result = {}
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
if case == "bad_parameter":
    slave.setReal([vr["k_2"]], [-1.0])
    result["exit"] = status(slave.exitInitializationMode)
elif case == "nan_input":
    slave.exitInitializationMode()
    slave.setReal([vr["x[1]"]], [0.1])
    result["step1"] = status(slave.doStep, 0.0, 0.001)
    result["u1"] = slave.getReal([vr["u"]])[0]
    slave.setReal([vr["x[2]"]], [float("nan")])
    result["step2"] = status(slave.doStep, 0.001, 0.001)
    result["u2"] = slave.getReal([vr["u"]])[0]
elif case == "fixed_while_stepping":
    slave.exitInitializationMode()
    result["set_r"] = status(slave.setInteger, [vr["r"]], [3])
    result["set_k2"] = status(slave.setReal, [vr["k_2"]], [-5.0])
    result["step"] = status(slave.doStep, 0.0, 0.001)
elif case == "plant_bad_parameter":
    slave.setReal([vr["pole_mass_kg"]], [-1.0])
    slave.setReal([vr["fall_limit_rad"]], [0.0])
    result["exit"] = status(slave.exitInitializationMode)
elif case == "plant_nan_input":
    slave.exitInitializationMode()
    result["step1"] = status(slave.doStep, 0.0, 0.001)
    result["theta1"] = slave.getReal([vr["theta"]])[0]
    slave.setReal([vr["tau_d"]], [float("inf")])
    result["step2"] = status(slave.doStep, 0.001, 0.001)
    result["theta2"] = slave.getReal([vr["theta"]])[0]
elif case == "plant_retune":
    slave.exitInitializationMode()
    result["set_good"] = status(slave.setReal, [vr["pole_mass_kg"]], [0.3])
    result["step1"] = status(slave.doStep, 0.0, 0.001)
    result["set_bad"] = status(slave.setReal, [vr["pole_mass_kg"]], [-0.3])
    result["theta"] = slave.getReal([vr["theta"]])[0]
    result["fallen"] = slave.getBoolean([vr["fallen"]])[0]
elif case == "state":
    slave.exitInitializationMode()
    slave.setReal([vr["x[1]"], vr["x[2]"]], [0.1, -0.3])
    for k in range(5):
        slave.doStep(k * 0.001, 0.001)
    saved = slave.serializeFMUstate(slave.getFMUstate())
    us = []
    for k in range(5, 10):
        slave.doStep(k * 0.001, 0.001)
        us.append(slave.getReal([vr["u"]])[0])
    state = slave.deSerializeFMUstate(saved)
    slave.setFMUstate(state)
    again = []
    for k in range(5, 10):
        slave.doStep(k * 0.001, 0.001)
        again.append(slave.getReal([vr["u"]])[0])
    result["same"] = us == again
    result["truncated"] = status(slave.deSerializeFMUstate, saved[:-8])
    result["short"] = status(slave.deSerializeFMUstate, saved[:16])
    crafted = bytearray(saved)
    crafted[0] ^= 0xFF
    result["crafted"] = status(slave.deSerializeFMUstate, bytes(crafted))
    result["u_after"] = slave.getReal([vr["u"]])[0]
    result["u_expected"] = again[-1]
result["messages"] = [m for m in messages if m]
print(json.dumps(result))
'''


def probe(*fmus: Path, case: str) -> list[dict]:
    """The PROBE case in one process per FMU, all at once; a crash fails here with its signal."""
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, str(fmu), case], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for fmu in fmus]
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, f"the host process ended with {proc.returncode}: {err[-2000:]}"
        results.append(json.loads(out.splitlines()[-1]))
    return results


@pytest.mark.parametrize("name,case", [("ArbfnnHosmc", "bad_parameter"), ("ArbfnnHosmc", "nan_input"),
                                       ("ArbfnnHosmc", "fixed_while_stepping"), ("CartPole", "plant_bad_parameter"),
                                       ("CartPole", "plant_nan_input"), ("CartPole", "plant_retune")])
def test_both_fmus_refuse_alike_naming_the_variable(fmu_dir, name, case):
    from hosmc.runner import builtin_fmu_path

    python, c = probe(builtin_fmu_path(fmu_dir, name, 2), native_build(fmu_dir, name), case=case)
    errors = lambda r: [m for m in r["messages"] if "ctl:" in m]  # noqa: E731
    assert {k: v for k, v in c.items() if k != "messages"} == {k: v for k, v in python.items() if k != "messages"}
    assert errors(c) and errors(c) == errors(python)
    named = {"bad_parameter": "k_2", "nan_input": "x[2]", "fixed_while_stepping": "r (value reference",
             "plant_bad_parameter": "pole_mass_kg", "plant_nan_input": "tau_d", "plant_retune": "pole_mass_kg"}[case]
    assert any(named in m for m in errors(c))


def test_the_native_state_round_trips_and_a_crafted_one_is_refused(native_fmu):
    (result,) = probe(native_fmu, case="state")
    assert result["same"], "the steps after a restored state differ from the first time"
    assert result["truncated"] != 0 and result["short"] != 0 and result["crafted"] != 0
    assert result["u_after"] == result["u_expected"]  # a refused state changed nothing
    for words in ("truncated or padded", "shorter than its header", "mark is wrong"):
        assert any(words in m for m in result["messages"]), words


def test_after_initialization_the_native_fmu_allocates_opens_and_locks_nothing(native_fmu, controller_fmu, tmp_path):
    """Counted by an LD_PRELOAD interposer (tests/native/rt_probe.c) over 5,000 steps of fmi2SetReal, fmi2DoStep
    and fmi2GetReal. The Python FMU under the same probe is the control: the probe sees its allocations and
    locks (the interpreter's), so a zero is a measurement."""
    from hosmc.builder.native import fmi_headers

    probe, host = tmp_path / "rt_probe.so", tmp_path / "rt_host"
    native_dir = ROOT / "tests" / "native"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(probe), str(native_dir / "rt_probe.c"), "-ldl"],
                   check=True)
    subprocess.run(["gcc", "-O1", "-o", str(host), str(native_dir / "rt_host.c"), f"-I{fmi_headers()}", "-ldl",
                    "-lm"], check=True)
    counts = {}
    for name, fmu in (("native", native_fmu), ("python", controller_fmu)):
        folder = tmp_path / name
        zipfile.ZipFile(fmu).extractall(folder)
        from fmpy import read_model_description

        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        done = subprocess.run([str(host), str(folder / "binaries" / "linux64" / "ArbfnnHosmc.so"), md.guid, "5000",
                               str(vr["x[1]"]), str(vr["x[2]"]), str(vr["u"]), (folder / "resources").as_uri()],
                              capture_output=True, text=True, timeout=300, env={"LD_PRELOAD": str(probe)})
        assert done.returncode == 0, done.stdout + done.stderr
        words = done.stdout.split()
        counts[name] = {words[i]: int(words[i + 1]) for i in range(0, 8, 2)}
    assert counts["native"] == {"allocations": 0, "opens": 0, "locks": 0, "failures": 0}
    assert counts["python"]["failures"] == 0 and counts["python"]["allocations"] > 0 and counts["python"]["locks"] > 0


def test_hosmc_build_native_builds_every_fmu_in_c_and_refuses_targets_without_it(tmp_path, capsys):
    from fmpy import read_model_description

    from hosmc.cli import main

    assert main(["build", "--out", str(tmp_path / "rig"), "--native", "--no-progress"]) == 0
    built = capsys.readouterr().out.split()
    assert [Path(p).name for p in built] == ["ArbfnnHosmc.fmu", "CartPole.fmu", "Duffing.fmu"]
    for path in built:
        assert read_model_description(path).generationTool.startswith("hosmc native")
    assert main(["build", "--out", str(tmp_path / "x"), "--target", "win64"]) == 2
    assert "--target" in capsys.readouterr().err
    assert main(["build", "--out", str(tmp_path / "y"), "--native", "--fmi", "3", "--no-progress"]) == 0
    for path in capsys.readouterr().out.split():
        model = read_model_description(path)
        assert model.fmiVersion == "3.0" and model.generationTool.startswith("hosmc native")
        names = zipfile.ZipFile(path).namelist()
        assert "sources/buildDescription.xml" in names and "sources/fmi3_front.c" in names


SIGNALS = [{"kind": 0, "amplitude": 2.5}, {"kind": 1, "time_s": 1.0, "amplitude": 3.0, "initial": -1.0},
           {"kind": 2, "time_s": 0.5, "duration_s": 1.25, "amplitude": 4.0},
           {"kind": 3, "time_s": 0.75, "slope_per_s": 2.0, "end_time_s": 2.0},
           {"kind": 4, "amplitude": 0.1, "frequency_rad_s": 3.0, "phase_rad": 0.3, "offset": 0.2}]


def signal_rows(fmu: Path, parameters: dict, change: tuple | None = None) -> tuple[list, list[str]]:
    """y[1..3] after initialization at t0 = 0.25 s and after each of 3000 steps of 1 ms (with `change`, a
    tunable (name, value) set at step 1500), and the instance's messages."""
    from hosmc.master.slave import open_slave
    from hosmc.runner import extracted

    slave = open_slave("signal", fmu, extracted(fmu))
    try:
        slave.watch(None)
        slave.instantiate(0.25, None, parameters)
        step, read = slave.per_step_calls()
        rows = [read()]
        for k in range(3000):
            if change is not None and k == 1500:
                slave.set_value(*change)
            step(0.25 + k * 1e-3, 1e-3)
            rows.append(read())
        return rows, list(slave.messages)
    finally:
        slave.close()


@pytest.mark.parametrize("signal", SIGNALS, ids=["constant", "step", "pulse", "ramp", "sine"])
def test_the_native_signal_source_is_the_python_one_bit_for_bit(fmu_dir, signal):
    """Every kind, three outputs (the signal and two derivatives), and a tunable changed while stepping."""
    from hosmc.builder.package import signal_fmu

    python, native = signal_fmu(fmu_dir, 3), signal_fmu(fmu_dir, 3, native=True)
    for change in (None, ("amplitude", 7.0) if signal["kind"] != 3 else ("slope_per_s", -1.5)):
        ours, _ = signal_rows(native, signal, change)
        theirs, _ = signal_rows(python, signal, change)
        assert ours == theirs
        assert len({row for row in ours}) > 1 or signal["kind"] == 0


def test_the_native_signal_source_has_the_python_interface_and_refuses_alike(fmu_dir):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from hosmc.builder.package import signal_fmu
    from hosmc.errors import SimulationError

    python, native = signal_fmu(fmu_dir, 2), signal_fmu(fmu_dir, 2, native=True)
    assert validate_fmu(str(native)) == []
    row = lambda v: (v.name, v.valueReference, v.type, v.causality, v.variability, v.start, v.unit, v.description)  # noqa: E731
    assert [row(v) for v in read_model_description(str(native)).modelVariables] == \
        [row(v) for v in read_model_description(str(python)).modelVariables]
    words = []
    for fmu in (python, native):
        with pytest.raises(SimulationError) as refused:
            signal_rows(fmu, {"kind": 2, "duration_s": -1.0})
        words.append(refused.value.detail)
    assert "duration_s" in words[0] and words[0] == words[1]


def test_export_ssp_native_ships_native_fmus_and_signal_sources(fmu_dir, tmp_path):
    from fmpy import read_model_description

    done = subprocess.run([sys.executable, "-m", "hosmc", "export-ssp", "T1_arbfnn", "--out", str(tmp_path / "t1"),
                           "--fmu-dir", str(fmu_dir), "--native"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    fmus = sorted((tmp_path / "t1" / "resources").glob("*.fmu"))
    assert len(fmus) >= 3  # the controller, the plant, and a signal source for the reference or the disturbance
    for fmu in fmus:
        assert read_model_description(str(fmu)).generationTool.startswith("hosmc native"), fmu.name
