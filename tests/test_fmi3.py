"""FMI 3.0: the same controller and plants as FMI 3.0 co-simulation FMUs, in fmpy, in our master beside FMI 2.0
ones, and in a C host; the error paths in processes of their own."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import fmpy
import pandas as pd
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from hosmc.config.scenario import load_scenario
from hosmc.errors import ScenarioError, SimulationError
from hosmc.fmu_common.arrays import array_runs, extents
from hosmc.fmu_src.laws.registry import LAWS
from hosmc.master.fmi3_slave import plan, views
from hosmc.master.slave import named_variables
from hosmc.runner import run_scenario
from tests.conftest import ROOT, opened

FMUS = ("ArbfnnHosmc", "CartPole", "Duffing")


def _description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


@pytest.mark.parametrize("name", FMUS)
def test_the_fmi3_fmus_validate_clean_and_declare_fmi3(fmu3_dir, name):
    fmu = fmu3_dir / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    root = _description(fmu)
    assert root.get("fmiVersion") == "3.0" and root.get("instantiationToken")
    assert root.find("CoSimulation").get("hasEventMode") == "false"
    names = zipfile.ZipFile(fmu).namelist()
    assert f"binaries/x86_64-linux/{name}.so" in names and not any(n.startswith("binaries/linux64") for n in names)
    variables = list(root.find("ModelVariables"))
    assert all(v.get("description") for v in variables)  # every variable has one
    assert [v.get("name") for v in variables if v.get("causality") == "independent"] == ["time"]
    outputs = {v.get("valueReference") for v in variables if v.get("causality") == "output"}
    structure = root.find("ModelStructure")
    assert {u.get("valueReference") for u in structure.findall("Output")} == outputs
    assert {u.get("valueReference") for u in structure.findall("InitialUnknown")} == outputs


def test_the_fmi3_controller_has_arrays_an_enumeration_and_the_fmi2_names(fmu_dir, fmu3_dir):
    root = _description(fmu3_dir / "ArbfnnHosmc.fmu")
    by_name = {v.get("name"): v for v in root.find("ModelVariables")}
    assert by_name["x"].tag == "Float64" and by_name["x"].find("Dimension").get("start") == "2"
    assert by_name["yd"].find("Dimension").get("start") == "3"
    assert by_name["law"].tag == "Enumeration" and by_name["law"].get("declaredType") == "Law"
    items = root.find("TypeDefinitions").find("EnumerationType").findall("Item")
    assert [(i.get("name"), int(i.get("value"))) for i in items] == [(law.name, law.number) for law in LAWS]
    fmi2 = {v.name: v for v in read_model_description(str(fmu_dir / "ArbfnnHosmc.fmu")).modelVariables}
    fmi3 = views(read_model_description(str(fmu3_dir / "ArbfnnHosmc.fmu")))
    assert set(fmi3) - {"time"} == set(fmi2)  # the same names, the arrays' elements included
    for name, var in fmi2.items():
        assert (fmi3[name].causality, fmi3[name].type) == (var.causality, var.type), name
    assert named_variables(fmu3_dir / "ArbfnnHosmc.fmu")["x[2]"].valueReference == (fmi3["x[1]"].valueReference[0], 1)


def test_the_plant_declares_units_and_display_units(fmu3_dir):
    root = _description(fmu3_dir / "CartPole.fmu")
    theta = next(v for v in root.find("ModelVariables") if v.get("name") == "theta")
    assert (theta.get("unit"), theta.get("displayUnit")) == ("rad", "deg")
    rad = next(u for u in root.find("UnitDefinitions") if u.get("name") == "rad")
    assert rad.find("DisplayUnit").get("name") == "deg"
    assert abs(float(rad.find("DisplayUnit").get("factor")) - 180 / 3.141592653589793) < 1e-12


def _fmpy_simulate(fmu: Path, out: Path, *extra: str) -> pd.DataFrame:
    done = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--output-file", str(out),
                           "--output-interval", "0.001", *extra], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    return pd.read_csv(out)


def test_fmpy_simulate_runs_the_fmi3_controller_with_its_example_input_as_the_fmi2_one(fmu_dir, fmu3_dir, tmp_path):
    """fmpy's CSV for arrays has one column per array (space-separated elements): example_input_fmi3.csv holds
    example_input.csv's values so (its yd is zero, left at the start value: fmpy cannot stack two arrays of
    different lengths, docs/fmi-notes.md)."""
    fmi2_input = pd.read_csv(ROOT / "fmu_src" / "example_input.csv")
    fmi3_input = pd.read_csv(ROOT / "fmu_src" / "example_input_fmi3.csv")
    pairs = fmi3_input["x"].str.split(" ", expand=True).astype(float)
    assert (pairs[0] == fmi2_input["x[1]"]).all() and (pairs[1] == fmi2_input["x[2]"]).all()
    assert (fmi2_input[["yd[1]", "yd[2]", "yd[3]"]] == 0).all().all()
    two = _fmpy_simulate(fmu_dir / "ArbfnnHosmc.fmu", tmp_path / "u2.csv", "--stop-time", "0.5", "--input-file",
                         str(ROOT / "fmu_src" / "example_input.csv"))
    three = _fmpy_simulate(fmu3_dir / "ArbfnnHosmc.fmu", tmp_path / "u3.csv", "--stop-time", "0.5", "--input-file",
                           str(ROOT / "fmu_src" / "example_input_fmi3.csv"))
    assert len(three) == 501 and three["u"].abs().max() > 1.0  # the law acted
    pd.testing.assert_frame_equal(two, three)


@pytest.mark.parametrize("name", ["CartPole", "Duffing"])
def test_fmpy_simulate_runs_the_fmi3_plants_as_the_fmi2_ones(fmu_dir, fmu3_dir, tmp_path, name):
    two = _fmpy_simulate(fmu_dir / f"{name}.fmu", tmp_path / "p2.csv", "--stop-time", "1")
    three = _fmpy_simulate(fmu3_dir / f"{name}.fmu", tmp_path / "p3.csv", "--stop-time", "1")
    assert len(three) == 1001
    pd.testing.assert_frame_equal(two, three)


def _with_fmi(scenario, versions: dict[str, int]):
    return replace(scenario, fmus=tuple(replace(f, fmi=versions.get(f.name, f.fmi)) for f in scenario.fmus))


@pytest.mark.integration
def test_table_1_arbfnn_as_fmi3_and_mixed_equals_the_fmi2_run_bit_for_bit(tmp_path):
    """The T1 ARBFNN scenario with both FMUs FMI 3.0, and with an FMI 3.0 controller beside an FMI 2.0 plant:
    every column of every row equal to the FMI 2.0 run (the same Python, through another C API)."""
    scenario = load_scenario("T1_arbfnn")
    fmu_dir = tmp_path / "fmus"
    fmi2 = run_scenario(scenario, fmu_dir).frame
    both = run_scenario(_with_fmi(scenario, {"controller": 3, "plant": 3}), fmu_dir).frame
    mixed = run_scenario(_with_fmi(scenario, {"controller": 3}), fmu_dir).frame
    assert len(fmi2) == 10001 and fmi2["plant.theta"].abs().iloc[-1] < 0.01  # a real run: it settled
    pd.testing.assert_frame_equal(fmi2, both, check_exact=True)
    pd.testing.assert_frame_equal(fmi2, mixed, check_exact=True)
    jacobi = replace(scenario, run=replace(scenario.run, algorithm="jacobi"))  # and the other algorithm
    pd.testing.assert_frame_equal(run_scenario(jacobi, fmu_dir).frame,
                                  run_scenario(_with_fmi(jacobi, {"plant": 3}), fmu_dir).frame, check_exact=True)
    assert read_model_description(str(fmu_dir / "fmi3" / "ArbfnnHosmc.fmu")).fmiVersion == "3.0"


def test_the_scenario_key_fmi_selects_the_build_and_is_checked(tmp_path, fmu_dir):
    text = (ROOT / "harness" / "config" / "scenarios" / "T1_arbfnn.toml").read_text()
    text = text.replace('[system.fmus.controller]\nfmu = "ArbfnnHosmc"',
                        '[system.fmus.controller]\nfmu = "ArbfnnHosmc"\nfmi = 3')
    path = tmp_path / "t1_fmi3.toml"
    path.write_text(text)
    assert load_scenario(path).fmu("controller").fmi == 3
    path.write_text(text.replace("fmi = 3", "fmi = 4"))
    with pytest.raises(ScenarioError, match=r"system\.fmus\.controller\.fmi.*must be 2 or 3"):
        load_scenario(path)
    # a file FMU: the key must agree with what the file is
    path.write_text(text.replace('fmu = "ArbfnnHosmc"\nfmi = 3', f'fmu = "{fmu_dir / "ArbfnnHosmc.fmu"}"\nfmi = 3'))
    with pytest.raises(ScenarioError, match=r"system\.fmus\.controller\.fmi.*an FMI 2 FMU"):
        run_scenario(load_scenario(path), tmp_path / "fmus")


@pytest.mark.integration
def test_the_ssp_export_refuses_fmi3_fmus_by_key(tmp_path):
    path = tmp_path / "t1_fmi3.toml"
    path.write_text((ROOT / "harness" / "config" / "scenarios" / "T1_arbfnn.toml").read_text().replace(
        '[system.fmus.plant]\nfmu = "CartPole"', '[system.fmus.plant]\nfmu = "CartPole"\nfmi = 3'))
    done = subprocess.run([sys.executable, "-m", "hosmc", "export-ssp", str(path), "--out", str(tmp_path / "x.ssp"),
                           "--fmu-dir", str(tmp_path / "fmus")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "system.fmus.plant.fmi" in done.stderr and "FMI 2.0" in done.stderr


def test_state_round_trip_and_serialization(fmu3_dir):
    """Take a state mid-run, serialize it, run on; restoring it (directly, and deserialized into another
    instance) repeats the same outputs bit for bit."""
    fmu = fmu3_dir / "ArbfnnHosmc.fmu"
    inputs = lambda k: [0.1 * (1 - k / 200), -0.05, 0.0, 0.0, 0.0]  # noqa: E731 (x[1], x[2], yd[1..3])
    names = ["x[1]", "x[2]", "yd[1]", "yd[2]", "yd[3]"]

    def run(slave, start, steps):
        us = []
        for k in range(start, start + steps):
            slave.set_real([slave.vr(n) for n in names], inputs(k))
            slave.step(k * 1e-3, 1e-3)
            us.append(slave.read()[slave.outputs.index("u")])
        return us

    with opened(fmu) as slave:
        assert slave.fmi == 3
        run(slave, 0, 50)
        state = slave.get_state()
        data = slave.serialize_state(state)
        first = run(slave, 50, 50)
        slave.set_state(state)
        again = run(slave, 50, 50)
        slave.free_state(state)
    with opened(fmu, name="other") as other:
        other.set_state(other.deserialize_state(data))
        restored = run(other, 50, 50)
    with pytest.raises(SimulationError, match="other: fmi3DoStep returned error .* not initialised"):
        other.step(0.1, 1e-3)  # closed: named in FMI 3.0's words
    assert max(abs(u) for u in first) > 1.0
    assert first == again == restored


def controller3(fmu3_dir: Path, implementation: str) -> Path:
    """The FMI 3.0 controller: the Python FMU, or its native build (the same fronts over the native back end)."""
    if implementation == "python":
        return fmu3_dir / "ArbfnnHosmc.fmu"
    from hosmc.runner import builtin_fmu_path

    return builtin_fmu_path(fmu3_dir, "ArbfnnHosmc", 2, fmi=3, implementation="native")


@pytest.mark.parametrize("implementation", ["python", "native"])
def test_the_fmi3_error_paths_in_a_process_of_their_own(fmu3_dir, tmp_path, implementation):
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "fmi3_probe.py"),
                           str(controller3(fmu3_dir, implementation)), str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr  # no signal, no traceback
    r = json.loads(done.stdout)

    def refused(case: str, *words: str) -> None:
        assert r[case]["status"] in (3, "NULL"), (case, r[case])
        text = " ".join(r[case]["messages"])
        assert all(w in text for w in words), (case, text)

    refused("wrong token", "instantiationToken {not-this-fmu} does not match")
    refused("event mode asked", "eventModeUsed = false")
    if implementation == "python":
        refused("resources without the slave", "lacks the slave module")
    else:  # a native FMU reads no resources: any resourcePath will do
        assert r["resources without the slave"]["status"] == 0
    assert r["percent in the path"]["status"] == 0  # a path is taken as it is: a%20b is a folder's name
    assert r["model exchange"]["value"] == "NULL" and "co-simulation only" in r["model exchange"]["messages"][0]
    # each refusal names what is wrong, and leads to Terminated (FMI 3.0, 2.3.1: any fmi3Error does)
    for case, words in [("doStep before initialization", ["fmi3DoStep is not allowed in state Instantiated"]),
                        ("law as Int32", ["law", "Enumeration", "fmi3SetInt64"]),
                        ("r as Int64", ["r (value reference", "fmi3SetInt32"]),
                        ("x with one value", ["nValues is 1", "hold 2 values"]),
                        ("set time", ["independent variable"]),
                        ("Float32", ["no Float32 variables"]),
                        ("enter event mode", ["no Event Mode"]),
                        ("crafted state", ["1e999 is not finite"] if implementation == "python" else
                         ["serialized state refused", "shorter than its header"]),
                        ("fixed parameter while stepping", ["law", "fixed parameter"])]:
        refused(case, *words)
        refused(f"{case}: then", "not allowed in state Terminated")
    assert r["time in Instantiated"]["value"] == [0.0] and r["law in Instantiated"]["value"] == [1]
    assert r["law read back"]["value"] == [2]
    assert r["x read back"]["value"] == [0.1, -0.2] and r["x and u together"]["value"][:2] == [0.1, -0.2]
    event, terminate, early, reached = r["a step"]["value"]
    assert (event, terminate, early) == (False, False, False) and reached == pytest.approx(0.251, abs=1e-15)
    assert r["time after the step"]["value"] == [reached]
    refused("serialize into a short buffer", "nothing was written")
    assert r["restore after the short buffer"]["status"] == 0
    refused("step with NaN", "x[1] = nan", "not finite")
    refused("step in Terminated", "not allowed in state Terminated")
    assert r["get in Terminated"]["status"] == 0
    # the state restored: Step Mode again (the machine state it was taken in), and the run goes on
    assert r["restore after the error"]["status"] == 0 and r["step after the restore"]["status"] == 0
    assert r["terminate"]["status"] == 0
    refused("step after terminate", "Terminated")
    assert r["reset"]["status"] == 0 and r["law after reset"]["value"] == [1]  # start values back
    assert r["a freed instance"]["status"] == 3  # an error (on stderr: the logger may be gone), not a crash
    assert "fmi3DoStep called with a component pointer, not a live instance" in done.stderr
    refused("exit with law out of range", "law = 99")
    # fmi3GetFloat64 with time: nValues checked against every value reference before anything is written
    for case in ("time x3, nValues 1", "time, nValues 0", "time and x, nValues 2"):
        c = r[f"canary: {case}"]
        assert c["status"] == 3 and all(c["untouched"]), (case, c)  # refused, and no double past nValues
    ok = r["canary: time and x, nValues 3"]
    assert ok["status"] == 0 and ok["first"] == pytest.approx(0.251, abs=1e-15) and all(ok["untouched"])


@pytest.fixture(scope="module")
def c_host3(tmp_path_factory) -> Path:
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to build the C host (and the FMU binary)")
    exe = tmp_path_factory.mktemp("c_host3") / "c_host3"
    subprocess.run(["gcc", "-O1", "-o", str(exe), str(ROOT / "tests" / "native" / "c_host3.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True)
    return exe


def _host_args(c_host3: Path, fmu: Path, folder: Path, steps: int, x: str) -> list[str]:
    zipfile.ZipFile(fmu).extractall(folder)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return [str(c_host3), str(folder / "binaries" / "x86_64-linux" / "ArbfnnHosmc.so"),
            str(folder / "resources") + "/", md.guid, str(steps), str(vr["u"]), str(vr["x"]), x]


def test_an_empty_resource_path_is_refused_in_fmi3_words(c_host3, fmu3_dir, tmp_path):
    args = _host_args(c_host3, fmu3_dir / "ArbfnnHosmc.fmu", tmp_path / "fmu", 1, "0.1,-0.2")
    args[2] = ""
    done = subprocess.run(args, env={}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 5 and "no resourcePath was given" in done.stderr, done.stderr
    assert "fmuResourceLocation" not in done.stderr


@pytest.mark.parametrize("unload, implementation", [(True, "python"), (False, "python"), (True, "native")])
def test_a_c_host_steps_the_fmi3_controller_with_an_empty_environment(c_host3, fmu3_dir, tmp_path, unload,
                                                                     implementation):
    """No PYTHONPATH, no HOSMC_PYTHON, no PATH: the binary finds the interpreter recorded at build (the native
    one needs none), and the outputs equal our master's with the Python FMU."""
    args = _host_args(c_host3, controller3(fmu3_dir, implementation), tmp_path / "fmu", 20, "0.1,-0.2")
    for _ in range(3):  # exit-time defects are intermittent: repeat
        done = subprocess.run(args + ([] if unload else ["--no-unload"]), env={}, capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 0, done.stderr
    in_c = [float(line) for line in done.stdout.split()]
    with opened(fmu3_dir / "ArbfnnHosmc.fmu") as slave:
        slave.set_real([slave.vr("x[1]"), slave.vr("x[2]")], [0.1, -0.2])
        in_master = []
        for k in range(20):
            slave.step(k * 1e-3, 1e-3)
            in_master.append(slave.read()[slave.outputs.index("u")])
    assert in_c == in_master and max(map(abs, in_c)) > 1.0


def test_a_c_host_gets_fmi3error_and_the_message_for_a_nan_input(c_host3, fmu3_dir, tmp_path):
    args = _host_args(c_host3, fmu3_dir / "ArbfnnHosmc.fmu", tmp_path / "fmu", 3, "nan,0")
    done = subprocess.run(args, env={}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 4 and "returned 3" in done.stderr, done.stderr  # fmi3Error (3) from fmi3DoStep
    assert "[3] logStatusError: c_host3: at t = 0 s: x[1] = nan: input is not finite" in done.stderr


def test_array_runs_and_plans():
    """The rule that makes arrays (consecutive value references, one signature, from base[1]) and the master's
    plan of an array call (each array once, whole; each value at its place)."""
    real = ("Real", "input", None)
    rows = [(3, "x[1]", real), (4, "x[2]", real), (5, "lo[1]", real), (6, "hi[1]", real), (7, "lo[2]", real),
            (8, "u", real), (9, "k[2]", real), (10, "y[1]", real), (11, "y[2]", ("Real", "output", None))]
    assert array_runs(rows) == {3: ("x", 2), 6: ("hi", 1)}  # lo's elements are apart, y's differ, k lacks [1]
    assert extents(rows) == (0, 0, 0, 2, 0, 1, 1, 1, 1, 1, 1, 1)
    assert plan([(3, 1), 8, (3, 0)], {3: 2}) == ([3, 8], 3, [1, 2, 0])


def test_fmi3_instances_in_two_threads_equal_the_same_instances_one_after_the_other(fmu3_dir):
    """Each thread creates, steps and frees its own instance (the core takes the GIL per call, whichever thread
    calls): the outputs equal those of the same runs made one after the other."""
    import threading

    fmu = fmu3_dir / "ArbfnnHosmc.fmu"

    def run(x0: float, out: dict) -> None:
        with opened(fmu, name=f"t{x0}") as slave:
            us = []
            for k in range(200):
                slave.set_real([slave.vr("x[1]"), slave.vr("x[2]")], [x0 * (1 - k / 400), -0.1])
                slave.step(k * 1e-3, 1e-3)
                us.append(slave.read()[slave.outputs.index("u")])
            out[x0] = us

    threaded: dict = {}
    threads = [threading.Thread(target=run, args=(x0, threaded)) for x0 in (0.1, -0.2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    serial: dict = {}
    for x0 in (0.1, -0.2):
        run(x0, serial)
    assert threaded == serial and threaded[0.1] != threaded[-0.2]


@pytest.mark.integration
def test_hosmc_build_fmi_3_writes_the_fmi3_fmus(tmp_path):
    done = subprocess.run([sys.executable, "-m", "hosmc", "build", "--out", str(tmp_path), "--fmi", "3", "--n", "3"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(Path(line).name for line in done.stdout.split()) == sorted(f"{name}.fmu" for name in FMUS)
    for name in FMUS:
        assert read_model_description(str(tmp_path / f"{name}.fmu")).fmiVersion == "3.0"
    x = next(v for v in read_model_description(str(tmp_path / "ArbfnnHosmc.fmu")).modelVariables if v.name == "x")
    assert x.dimensions[0].start == 3  # --n 3: the array has three elements
    refused = subprocess.run([sys.executable, "-m", "hosmc", "build", "--out", str(tmp_path), "--fmi", "4"],
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "--fmi" in refused.stderr


def test_the_description_writer_names_arrays_in_the_model_structure():
    """An output that depends on array elements depends on the array (FMI 3.0 has no element value references),
    once; the elements' own value references do not appear."""
    from hosmc.builder.fmi3_description import fmi3_description

    fmi2 = b"""<fmiModelDescription fmiVersion="2.0" modelName="M" guid="{g}">
      <CoSimulation modelIdentifier="M"/>
      <ModelVariables>
        <ScalarVariable name="x[1]" valueReference="0" causality="input"
          description="a"><Real start="1"/></ScalarVariable>
        <ScalarVariable name="x[2]" valueReference="1" causality="input"
          description="b"><Real start="2"/></ScalarVariable>
        <ScalarVariable name="y" valueReference="2" causality="output" description="c"><Real/></ScalarVariable>
      </ModelVariables>
      <ModelStructure><Outputs><Unknown index="3" dependencies="1 2"/></Outputs></ModelStructure>
    </fmiModelDescription>"""
    root = ET.fromstring(fmi3_description(fmi2))
    x = next(v for v in root.find("ModelVariables") if v.get("name") == "x")
    assert (x.get("valueReference"), x.get("start"), x.find("Dimension").get("start")) == ("0", "1 2", "2")
    assert [(o.get("valueReference"), o.get("dependencies")) for o in root.find("ModelStructure")] == [("2", "0")]
    time = next(v for v in root.find("ModelVariables") if v.get("causality") == "independent")
    assert time.get("valueReference") == "3"  # one past the last
