"""The FMU binary at its boundary, through a scripted C host (tests/native/fmi_host.c) and fmpy's low-level
calls, each in a subprocess so that a crash shows as a signal: resource URIs, instantiation checks, the FMI 2.0
co-simulation state machine, parameters and types, FMU states, threads, and where Python comes from."""
from __future__ import annotations

import os
import re
import site
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

from hosmc.fmu_common import adapter
from hosmc.fmu_common import slave as slave_base
from tests.conftest import ROOT

pytestmark = pytest.mark.integration
WEIRD = "dir ü#+= x"  # a space and characters fmpy percent-encodes


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("host") / "fmi_host"
    subprocess.run(["gcc", "-O1", "-o", str(exe), str(ROOT / "tests" / "native" / "fmi_host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl", "-lpthread"], check=True)
    return exe


class Unpacked:
    """An FMU extracted into `folder`: its binary, GUID, resources URI and value references."""

    def __init__(self, fmu: Path, folder: Path, implementation: str = "python"):
        self.fmu, self.implementation = fmu, implementation
        zipfile.ZipFile(fmu).extractall(folder)
        md = read_model_description(str(fmu))
        self.folder, self.guid = folder, md.guid
        self.binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        self.uri = (folder / "resources").as_uri()
        self.vr = {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture(scope="module", params=["python", "native"])
def controller(request, controller_fmu, fmu_dir, tmp_path_factory) -> Unpacked:
    """The controller FMU as each implementation builds it: every probe here holds for both."""
    from hosmc.runner import builtin_fmu_path

    fmu = controller_fmu if request.param == "python" else \
        builtin_fmu_path(fmu_dir, "ArbfnnHosmc", 2, fmi=2, implementation="native")
    return Unpacked(fmu, tmp_path_factory.mktemp("c") / WEIRD, request.param)


def run(host: Path, fmu: Unpacked, *commands: str, uri: str | None = None, env: dict | None = None):
    """The host's lines ("call status") and its stderr; a crash fails here, with the signal. `@name` in a
    command is the value reference of that variable, from the model description."""
    commands = [re.sub(r"@([\w\[\]]+)", lambda m: str(fmu.vr[m.group(1)]), c) for c in commands]
    done = subprocess.run([str(host), str(fmu.binary), fmu.guid, uri or fmu.uri, *commands], capture_output=True,
                          text=True, timeout=120, env={} if env is None else env)
    assert done.returncode == 0, f"host exited with {done.returncode}: {done.stderr}"
    return done.stdout.splitlines(), done.stderr


def statuses(lines: list[str]) -> list[int]:
    """The status of every call after the instantiation, in order (get lines carry their value after it)."""
    return [int(line.split()[1]) for line in lines
            if re.match(r"^\S+ -?\d+( |$)", line) and not line.startswith(("inst", "serialized", "a ", "b "))]


INIT = ("inst", "setup", "enter", "exit")


def test_the_header_and_the_python_side_agree():
    header = (ROOT / "fmu_common" / "binary" / "hosmc_binding.h").read_text()
    defined = {m[0]: int(m[1]) for m in re.findall(r"#define (HOSMC_\w+) \(?(\d+)", header)}
    assert defined["HOSMC_BINDING_VERSION"] == slave_base.BINDING_VERSION
    assert (defined["HOSMC_KIND_REAL"], defined["HOSMC_KIND_BOOLEAN"]) == \
        (slave_base.KIND_REAL, slave_base.KIND_BOOLEAN)
    assert (defined["HOSMC_STEP_LOGGED"], defined["HOSMC_STEP_REFUSED"], defined["HOSMC_STEP_RAISED"]) == \
        (slave_base.STEP_LOGGED, slave_base.STEP_REFUSED, slave_base.STEP_RAISED)
    assert defined["HOSMC_REFUSED"] == adapter.REFUSED
    assert (defined["HOSMC_INSTANTIATED"], defined["HOSMC_INITIALIZATION_MODE"], defined["HOSMC_STEP_COMPLETE"]) == \
        (adapter.INSTANTIATED, adapter.INITIALIZATION_MODE, adapter.STEP_COMPLETE)


def test_the_binary_links_no_libpython_and_is_the_only_one(controller):
    needed = subprocess.run(["readelf", "-d", str(controller.binary)], capture_output=True, text=True).stdout
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(controller.binary)], capture_output=True,
                               text=True).stdout
    assert "libpython" not in needed and not re.search(r"\bPy\w+", undefined)
    binaries = [n for n in zipfile.ZipFile(controller.fmu).namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/linux64/ArbfnnHosmc.so"]  # pythonfmu's own binaries are gone


@pytest.mark.parametrize("form", ["file:///", "file:/", "file://localhost/", "FILE://LocalHost/", "plain"])
def test_every_resource_uri_form_instantiates_and_steps(host, controller, form):
    path = str(controller.folder / "resources")
    uri = path if form == "plain" else form + controller.uri[len("file:///"):]
    lines, _ = run(host, controller, *INIT, "step=0,0.001", f"getr={controller.vr['u']}", "free", uri=uri)
    assert lines[0] == "inst instance" and statuses(lines) == [0, 0, 0, 0, 0, 0]


@pytest.mark.parametrize("command,uri,message", [
    ("inst", "file:///no/such/folder", "resources folder /no/such/folder .* does not exist"),
    ("inst", "file://server/share/resources", "names the host 'server'"),
    ("inst", "http://localhost/resources", "fmuResourceLocation http://localhost/resources is neither a file URI"),
    ("inst", "file:///tmp", "lacks the slave module"),
    ("inst-guid={0000}", None, r"GUID \{0000\} does not match"),
    ("inst-me", None, "co-simulation only, and fmuType 0 \\(Model Exchange\\)"),
])
def test_instantiate_refuses_with_a_message(host, controller, command, uri, message):
    if uri and controller.implementation == "native":  # it reads no resources: any location instantiates
        lines, _ = run(host, controller, *INIT, "step=0,0.001", "free", uri=uri)
        assert lines[0] == "inst instance" and statuses(lines) == [0, 0, 0, 0, 0]
        return
    lines, err = run(host, controller, command, "step=0,0.001", uri=uri)
    assert lines[0].endswith("NULL") and re.search(message, err), err
    assert statuses(lines) == [3]  # and the NULL component is refused, not dereferenced


@pytest.mark.parametrize("commands,expected,state", [
    (("inst", "step=0,0.001"), [3], "Instantiated"),
    (("inst", "exit"), [3], "Instantiated"),
    (("inst", "getr=@u", "terminate"), [3, 3], "Instantiated"),
    (("inst", "setup", "enter", "terminate"), [0, 0, 3], "Initialization Mode"),
    (("inst", "setup", "enter", "enter"), [0, 0, 3], "Initialization Mode"),
    (("inst", "setup", "enter", "step=0,0.001"), [0, 0, 3], "Initialization Mode"),
    ((*INIT, "setup"), [0, 0, 0, 3], "Step Complete"),
    ((*INIT, "terminate", "setr=@x[1],1"), [0, 0, 0, 0, 3], "Terminated"),
    ((*INIT, "terminate", "step=0,0.001"), [0, 0, 0, 0, 3], "Terminated"),
    ((*INIT, "terminate", "terminate"), [0, 0, 0, 0, 3], "Terminated"),
    ((*INIT, "setr=@x[1],nan", "step=0,0.001", "step=0,0.001", "setr=@x[1],1", "terminate"), [0, 0, 0, 0, 3, 3, 3, 3],
     "Error"),
])
def test_out_of_state_calls_answer_error_naming_call_and_state(host, controller, commands, expected, state):
    lines, err = run(host, controller, *commands, "free")
    assert statuses(lines)[:-1] == expected
    assert f"is not allowed in state {state}" in err


def test_every_message_has_a_declared_category(host, controller):
    declared = {c.name for c in read_model_description(str(controller.fmu)).logCategories}
    _, err = run(host, controller, *INIT, "step=0,0.001", "setr=@x[1],nan", "step=0.001,0.001", "step=0.001,0.001",
                 "free")
    categories = re.findall(r"^\[\d\] host (\S+):", err, re.M)
    assert len(categories) == 2 and set(categories) <= declared and "logStatusError" in categories


def test_a_step_beyond_the_laws_validity_is_taken_with_one_warning(host, controller):
    lines, err = run(host, controller, *INIT, "step=0,1e9", "step=1e9,1e9", "step=0,0", "free")
    assert statuses(lines) == [0, 0, 0, 0, 0, 3, 0]
    assert err.count("far beyond what a sampled sliding-mode law is made for") == 1 and "[1] host" in err


def test_the_error_state_allows_reset_and_state_restore(host, controller):
    lines, err = run(host, controller, *INIT, "step=0,0.001", "getstate", "setr=@x[1],nan", "step=0.001,0.001",
                     f"getr={controller.vr['u']}", "setstate", "setr=@x[1],0.1", "step=0.001,0.001", "reset",
                     "setup", "enter", "exit", "step=0,0.001", "free")
    assert statuses(lines) == [0, 0, 0, 0, 0, 0, 3] + [0] * 10
    assert "x[1] = nan: input is not finite" in err


def test_state_after_terminate_and_a_freed_instance(host, controller):
    """fmi2GetFMUstate is allowed in Terminated (FMI 2.0 table of 4.2.4); calls on a freed instance and a second
    free are errors on stderr (its logger may be gone with it), never a crash."""
    lines, err = run(host, controller, *INIT, "terminate", "getstate", "free", "step=0,0.001", "free")
    assert statuses(lines) == [0, 0, 0, 0, 0, 0, 3, 0]
    assert err.count("not a live instance of this FMU") == 2


def test_a_fixed_parameter_after_initialization_is_an_error(host, controller):
    law, k_2 = controller.vr["law"], controller.vr["k_2"]
    lines, err = run(host, controller, "inst", "setup", "enter", f"seti={law},2", "exit", f"seti={law},3",
                     f"geti={law}", f"setr={k_2},90", "step=0,0.001", "free")
    assert statuses(lines) == [0, 0, 0, 0, 3, 0, 0, 0, 0]
    assert f"geti={law} 0 2" in lines  # the refused change left the law as it was
    assert "law (value reference" in err and "is a fixed parameter" in err


def test_wrong_types_and_unknown_references_are_errors_not_fatal(host, controller):
    lines, err = run(host, controller, *INIT, f"setr={controller.vr['law']},2", f"geti={controller.vr['k_2']}",
                     "getr=999999", f"setr={controller.vr['u']},1", "step=0,0.001", "free")
    assert statuses(lines) == [0, 0, 0, 3, 3, 3, 3, 0, 0]
    assert "law (value reference" in err and "is an Integer variable, not a Real" in err
    assert "no variable has value reference 999999" in err and "u (value reference" in err


def test_serialization_copies_exactly_the_state_and_refuses_a_wrong_size(host, controller):
    lines, err = run(host, controller, *INIT, "step=0,0.001", "getstate", "serialize-size=100000", "serialize",
                     "deserialize", "setstate", "step=0.001,0.001", "free")
    sizes = [line for line in lines if line.startswith("serialized")]
    assert all(line.endswith("64 guard bytes untouched") for line in sizes)
    assert statuses(lines) == [0, 0, 0, 0, 0, 3, 0, 0, 0, 0, 0]
    assert "the buffer given is 100000 bytes" in err


@pytest.mark.parametrize("text,why", [('{"params": NaN}', "NaN is not a finite number"),
                                      ('{"x": 1e999}', "1e999 is not finite"),
                                      ("[" * 100000, "RecursionError"), ("[1, 2]", "not a JSON object"),
                                      ("\\xff", "Expecting value|UnicodeDecodeError")])
def test_a_crafted_state_is_refused_and_the_instance_goes_on(host, controller, text, why):
    if controller.implementation == "native":  # a fixed binary record, not JSON: a short text is refused as such
        why = "shorter than its header|its mark is wrong"
    lines, err = run(host, controller, *INIT, "step=0,0.001", f"deserialize-text={text}", "step=0.001,0.001", "free")
    assert statuses(lines) == [0, 0, 0, 0, 3, 0, 0]
    assert "serialized state refused" in err and re.search(why, err), err


@pytest.mark.parametrize("step,message", [("step=nan,0.001", "must be finite"), ("step=0.5,0", "positive"),
                                          ("step=0.5,-1", "positive"), ("step=0.5,inf", "positive"),
                                          ("step=0.0005,0.001", "before the end of the last step")])
def test_do_step_refuses_bad_times_and_the_instance_goes_on(host, controller, step, message):
    lines, err = run(host, controller, *INIT, "step=0,0.001", step, "step=0.001,0.001", "lastsuccessful", "free")
    assert statuses(lines) == [0, 0, 0, 0, 3, 0, 0, 0] and message in err
    assert "lastsuccessful 0 0.002" in lines


def test_instances_in_two_threads_equal_the_same_instances_in_one(host, controller):
    spec = f"200,{controller.vr['x[1]']},{controller.vr['u']}"
    threaded, _ = run(host, controller, f"threads={spec}")
    serial, _ = run(host, controller, f"serial={spec}")
    assert len(threaded) == 400 and sorted(threaded) == sorted(serial)


def test_two_hosmc_fmus_in_one_process_share_one_interpreter(host, controller, plant_fmu, tmp_path):
    plant = Unpacked(plant_fmu, tmp_path / "plant")
    other = f"other={plant.binary},{plant.guid},{plant.uri},{plant.vr['theta']}"
    lines, err = run(host, controller, *INIT, "step=0,0.001", other, "step=0.001,0.001", "free")
    assert "other 0 0.1000006946324" in " ".join(lines) and statuses(lines) == [0, 0, 0, 0, 0, 0, 0], err


def test_a_host_that_exits_with_a_live_instance_exits_cleanly(host, controller):
    for _ in range(5):
        lines, _ = run(host, controller, *INIT, "step=0,0.001", "exit-now")
        assert statuses(lines) == [0, 0, 0, 0]


def test_fmpy_simulate_and_hosmc_run_in_a_tmpdir_named_with_a_space_and_umlaut(controller_fmu, plant_fmu,
                                                                             fmu_dir, tmp_path):
    tmpdir = tmp_path / "tmp ü#+ dir"
    tmpdir.mkdir()
    env = {**os.environ, "TMPDIR": str(tmpdir)}
    done = subprocess.run([sys.executable, "-m", "hosmc", "run", "T1_pid", "--out", str(tmp_path / "run"),
                           "--fmu-dir", str(fmu_dir)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "IAE" in done.stdout, done.stderr
    example = ["--input-file", str(ROOT / "fmu_src" / "example_input.csv")]
    for fmu, extra in [(plant_fmu, []), (controller_fmu, example)]:
        done = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(fmu), "--stop-time", "0.1", *extra,
                               "--output-file", str(tmp_path / f"{fmu.stem}.csv")], env=env, capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr


LOW_LEVEL = textwrap.dedent("""
    import sys
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    from fmpy import extract
    fmu = sys.argv[1]
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="low")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    def status(call, *args):
        try:
            call(*args)
            return 0
        except FMICallException as err:
            return err.status
    print("= getReal-unknown", status(s.getReal, [999999]))
    print("= getBoolean-on-real", status(s.getBoolean, [vr["u"]]))
    print("= setReal-output", status(s.setReal, [vr["u"]], [1.0]))
    print("= deserialize-17MiB", status(s.deSerializeFMUstate, b"{" + b" " * (17 << 20) + b"}"))
    print("= doStep", status(s.doStep, 0.0, 0.001))
    s.terminate()
    s.freeInstance()
    print("= done")
""")


def test_fmpy_low_level_calls_get_errors_not_fatal(controller_fmu, tmp_path):
    script = tmp_path / "low.py"
    script.write_text(LOW_LEVEL)
    done = subprocess.run([sys.executable, str(script), str(controller_fmu)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    results = [line[2:] for line in done.stdout.splitlines() if line.startswith("= ")]  # fmpy logs on stdout too
    assert results == ["getReal-unknown 3", "getBoolean-on-real 3", "setReal-output 3", "deserialize-17MiB 3",
                       "doStep 0", "done"]
    assert "no variable has value reference 999999" in done.stdout
    assert "refused a state of 17825794 bytes" in done.stdout


def test_a_moved_build_venv_is_replaced_in_the_documented_order(host, tmp_path):
    """An FMU built in a venv that is then renamed: with nothing else found, fmi2Instantiate fails with the one
    documented line; with HOSMC_PYTHON naming the moved venv's python it runs."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True)
    # the new venv sees this environment's packages (hosmc among them), whether that is the base interpreter
    # or a venv of its own: a .pth line that adds each of its site folders, their .pth files processed
    inner = next((venv / "lib").glob("python3*")) / "site-packages"
    (inner / "hosmc_test_env.pth").write_text("".join(f"import site; site.addsitedir({folder!r})\n"
                                                      for folder in site.getsitepackages()))
    out = tmp_path / "fmus"
    build = f"from hosmc.builder.package import build_plant; build_plant({str(out)!r})"
    subprocess.run([str(venv / "bin" / "python"), "-c", build],
                   check=True, capture_output=True, cwd=ROOT)
    plant = Unpacked(out / "CartPole.fmu", tmp_path / "plant")
    assert f"executable={venv}/bin/python" in (plant.folder / "resources" / "hosmc_python.txt").read_text()
    moved = venv.rename(tmp_path / "moved")
    done = subprocess.run([str(host), str(plant.binary), plant.guid, plant.uri, "inst"], capture_output=True,
                          text=True, timeout=120, env={"PATH": str(tmp_path)})
    assert done.returncode == 0 and "inst NULL" in done.stdout
    assert "no usable Python 3." in done.stderr and "recorded at build" in done.stderr
    assert "Set HOSMC_PYTHON to a Python" in done.stderr and done.stderr.count("\n") == 1
    lines, _ = run(host, plant, *INIT, "step=0,0.001", "free", env={"HOSMC_PYTHON": str(moved / "bin" / "python")})
    assert statuses(lines) == [0, 0, 0, 0, 0]


@pytest.mark.parametrize("script,reason", [
    ("exit 3", r"exit code 3\)"),
    ("kill -SEGV $$", r"killed by signal 11, Segmentation fault"),
    ("exec /no/such/program", r"exit code 127: it cannot be run"),
])
def test_a_candidate_python_that_cannot_run_is_reported_by_exit_code_or_signal(host, plant_fmu, tmp_path, script,
                                                                                reason):
    """Not a raw wait status (a Python that cannot start was reported as "exit status 32512")."""
    fake = tmp_path / "python3"
    fake.write_text(f"#!/bin/sh\n{script}\n")
    fake.chmod(0o755)
    plant = Unpacked(plant_fmu, tmp_path / "plant")
    (plant.folder / "resources" / "hosmc_python.txt").write_text("executable=/no/such/python\n")
    done = subprocess.run([str(host), str(plant.binary), plant.guid, plant.uri, "inst"], capture_output=True,
                          text=True, timeout=120, env={"HOSMC_PYTHON": str(fake), "PATH": "/nonexistent"})
    assert done.returncode == 0 and "inst NULL" in done.stdout
    assert re.search(reason, done.stderr) and "exit status" not in done.stderr, done.stderr
