"""Nothing lost, nothing silent: a study survives a run that kills its process and resumes after being killed;
`hosmc run` never leaves a result that looks complete, whatever kills it; memory does not grow with the
horizon; every malformed input is refused at load with exit 2, one line, file and key."""
from __future__ import annotations

import json
import resource
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from hosmc.builder.package import build_package
from hosmc.cli import main
from hosmc.config.scenario import BUILTIN_DIR
from hosmc.results import PARTIAL
from hosmc.studies.metrics import metrics_from_csv
from tests.conftest import ROOT, kill_after_journal_lines

pytestmark = pytest.mark.integration


def hosmc(*args, timeout=600, **kwargs):
    return subprocess.run([sys.executable, "-m", "hosmc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, **kwargs)


@pytest.fixture(scope="module")
def crash_study(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("crash")
    build_package("tests.fixtures.crashing", "crashing_slave", "Crashing", folder / "Crashing.fmu")
    (folder / "crash.toml").write_text('[system.fmus.dut]\nfmu = "Crashing.fmu"\n[run]\nhorizon_s = 0.05\n'
                                       'step_size_s = 0.001\n[metrics]\noutput = "dut.out"\ncontrol = "dut.out"\n')
    (folder / "study.toml").write_text('base = "crash.toml"\n[grid]\n"dut.crash" = [0, 1, 0, 0]\n')
    return folder


def test_a_run_that_kills_its_worker_is_recorded_and_the_study_goes_on(crash_study, fmu_dir, tmp_path):
    done = hosmc("sweep", crash_study / "study.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir,
                 "--workers", "2", "--no-progress")
    assert done.returncode == 0, done.stderr
    runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert list(runs["status"]) == ["ok", "failed", "ok", "ok"]
    assert runs["error"][1].startswith("run process died (signal 11 (SIGSEGV), signal 11 (SIGSEGV))")
    assert "2 times" in runs["error"][1]  # tried once more in a fresh process, then recorded
    assert (runs["IAE"][[0, 2, 3]] > 0).all()
    journal = [json.loads(line) for line in (tmp_path / "out" / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["run"] for r in journal) == [0, 1, 2, 3]


def test_resume_after_the_whole_study_was_killed_runs_only_the_missing_runs(fmu_dir, tmp_path):
    sweep = ROOT / "tests" / "sweeps" / "small.toml"
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "hosmc", "sweep", str(sweep), "--out", str(out), "--fmu-dir",
                             str(fmu_dir), "--workers", "1", "--no-progress"], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / "runs.jsonl"
    recorded = kill_after_journal_lines(proc, journal, 2)  # the study and its workers, at once
    assert 2 <= len(recorded) < 8 and not (out / "runs.csv").exists()
    done = hosmc("sweep", sweep, "--resume", out, "--fmu-dir", fmu_dir, "--workers", "1")
    assert done.returncode == 0, done.stderr
    assert f"resuming: {len(recorded)} of 8 runs recorded" in done.stderr
    assert f"{8 - len(recorded)} to run" in done.stderr
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs["run"]) == list(range(8)) and (runs["status"] == "ok").all()
    lines = journal.read_text().splitlines()
    assert len(lines) == 8  # each run once: the recorded ones were not run again


def test_resume_refuses_a_study_that_changed(fmu_dir, tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    (out / "runs.jsonl").write_text(json.dumps({"run": 0, "scenario": "other.toml"}) + "\n")
    assert main(["sweep", str(ROOT / "tests" / "sweeps" / "small.toml"), "--resume", str(out), "--fmu-dir",
                 str(fmu_dir)]) == 2


def consistent(out: Path) -> str:
    """What the folder holds: 'complete' (a summary that vouches for its rows), or why it is not complete."""
    if not (out / "metrics.json").exists():
        return "no summary"
    summary = json.loads((out / "metrics.json").read_text())
    metrics, rows = metrics_from_csv(out / "result.csv", "plant.theta", "controller.u")
    assert rows == summary["steps"] + 1, "a summary beside rows of another run"
    if summary["metrics"]:
        assert metrics["IAE"] == pytest.approx(summary["metrics"]["IAE"], rel=1e-12), "a summary of another run"
    else:  # interrupted before its metrics were computed
        assert not summary["completed"]
    return "complete" if summary["completed"] else "incomplete: " + summary["error"]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_a_killed_or_interrupted_run_never_leaves_a_result_that_looks_complete(fmu_dir, tmp_path, sig):
    out = tmp_path / "out"
    assert hosmc("run", "T1_pid", "--out", out, "--fmu-dir", fmu_dir).returncode == 0  # an earlier result
    assert consistent(out) == "complete"
    outcomes = set()
    for delay in (0.3, 0.9, 1.5, 2.1, 2.7):
        proc = subprocess.Popen([sys.executable, "-m", "hosmc", "run", "T1_arbfnn", "--out", str(out), "--fmu-dir",
                                 str(fmu_dir)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, err
        if sig == signal.SIGINT:  # or SIGINT itself, when it lands in Python's own start-up or shutdown, outside
            assert proc.returncode in (0, 130, -signal.SIGINT), err  # hosmc's code: the folder is checked below
        state = consistent(out)
        outcomes.add(state.split(":")[0])
        if proc.returncode == 130 and (out / "metrics.json").exists():
            summary = json.loads((out / "metrics.json").read_text())
            # the earlier run, this one stopped early, or this one complete when the signal came after its commit
            # (the rows and the summary agree: `consistent` checked them above)
            assert summary["scenario"] == "T1-PID" or not summary["completed"] or summary["steps"] == 10000
    assert outcomes <= {"complete", "incomplete", "no summary"}


def peak_rss_mib(scenario: Path, out: Path, fmu_dir: Path) -> float:
    probe = ("import resource, subprocess, sys\n"
             "subprocess.run([sys.executable, '-m', 'hosmc', 'run', sys.argv[1], '--out', sys.argv[2], '--fmu-dir', "
             "sys.argv[3]], check=True, capture_output=True)\n"
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    done = subprocess.run([sys.executable, "-c", probe, str(scenario), str(out), str(fmu_dir)], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return int(done.stdout) / 1024


def test_memory_does_not_grow_with_the_horizon(fmu_dir, tmp_path):
    text = (BUILTIN_DIR / "T1_pid.toml").read_text()
    peaks = {}
    for horizon in (30, 150):
        scenario = tmp_path / f"h{horizon}.toml"
        scenario.write_text(text.replace("horizon_s = 10.0", f"horizon_s = {horizon}.0"))
        assert f"horizon_s = {horizon}.0" in scenario.read_text()
        peaks[horizon] = peak_rss_mib(scenario, tmp_path / f"out{horizon}", fmu_dir)
        assert len(pd.read_csv(tmp_path / f"out{horizon}" / "result.csv")) == horizon * 1000 + 1
    # recorded in memory, 120 s more at 1 kHz would be about 230 MiB more
    assert peaks[150] - peaks[30] < 10, peaks


def scenario_with(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (BUILTIN_DIR / "T1_arbfnn.toml").read_text()
    assert old in text, old
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


REFUSED = [  # (name, old text, new text, key named in the message)
    ("law_float", "law = 1", "law = 2.9", "system.fmus.controller.parameters.law"),
    ("gain_bool", "k_2 = 150.0", "k_2 = true", "system.fmus.controller.parameters.k_2"),
    ("start", "[run]", "[run]\nstart_time_s = 1e17", "run.start_time_s"),
    ("decimation", "[run]", "[run]\ndecimation = { controller = 20000 }", "run.decimation.controller"),
    ("record", "[run]", '[run]\nrecord = ["plant.nosuch"]', "run.record[0]"),
    ("metrics", 'output = "plant.theta"', 'output = "plant.nosuch"', "metrics.output"),
    ("order", 'order = ["controller", "plant"]', 'order = [{ a = 1 }, "plant"]', "run.order[0]"),
    ("seed", "[run]", '[[events.noise]]\ntarget = "controller.x[1]"\nstd = 0.001\nseed = -1\n[run]',
     "events.noise[0].seed"),
    ("instance", "[system.fmus.plant]", '[system.fmus."../evil"]\nfmu = "CartPole"\n[system.fmus.plant]',
     'system.fmus.../evil'),
    ("change", "[run]", '[[events.parameter_changes]]\ntarget = "plant.nosuch"\ntime_s = 1.0\nvalue = 1.0\n[run]',
     "events.parameter_changes[0].target"),
]


@pytest.mark.parametrize("name,old,new,key", REFUSED, ids=[r[0] for r in REFUSED])
def test_malformed_scenarios_are_refused_at_load_naming_file_and_key(fmu_dir, tmp_path, capsys, name, old, new, key):
    path = scenario_with(tmp_path, name, old, new)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: {key}: "), err
    assert not (tmp_path / "out" / "result.csv").exists()


def test_files_and_options_that_cannot_run_are_refused_in_one_line(fmu_dir, tmp_path, capsys):
    cut = tmp_path / "cut.fmu"
    cut.write_bytes((fmu_dir / "CartPole.fmu").read_bytes()[:5000])  # a download cut short
    (tmp_path / "folder.fmu").mkdir()
    (tmp_path / "loop.fmu").symlink_to(tmp_path / "loop.fmu")
    bomb = tmp_path / "bomb.fmu"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("modelDescription.xml", "<fmiModelDescription/>")
        archive.writestr("resources/zeros.bin", b"\0" * (64 << 20))
    cases = {name: scenario_with(tmp_path, name.split(".")[0], 'fmu = "CartPole"', f'fmu = "{name}"')
             for name in ("cut.fmu", "folder.fmu", "loop.fmu", "bomb.fmu")}
    (tmp_path / "latin1.toml").write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    cases["latin1"] = tmp_path / "latin1.toml"
    messages = {}
    for name, path in cases.items():
        assert main(["run", str(path), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: {path}: "), (name, err)
        messages[name] = err[0]
    assert "system.fmus.plant.fmu" in messages["cut.fmu"] and "not an FMU" in messages["cut.fmu"]
    assert "not an FMU" in messages["folder.fmu"] and "system.fmus.plant.fmu" in messages["loop.fmu"]
    assert "zip bomb" in messages["bomb.fmu"] and "(file): is not UTF-8 text" in messages["latin1"]
    for argv, key in ((["--real-time", "--rt-factor", "inf"], "--rt-factor"),
                      (["--real-time", "--engine", "libcosim"], "--real-time")):
        assert main(["run", "T1_pid", "--out", str(tmp_path / "out"), *argv]) == 2
        assert capsys.readouterr().err.startswith(f"error: (command line): {key}: ")


def test_a_size_bombed_fmu_is_refused_before_extraction(tmp_path):
    from hosmc.builder.unpack import UnsafeArchiveError, safe_extract

    bomb = tmp_path / "bomb.fmu"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("resources/zeros.bin", b"\0" * (64 << 20))
    assert bomb.stat().st_size < 1 << 20
    with pytest.raises(UnsafeArchiveError, match="zip bomb"):
        safe_extract(bomb, tmp_path / "x")
    assert not (tmp_path / "x" / "resources").exists()


def test_a_csv_signal_with_a_short_row_is_refused(tmp_path, capsys):
    (tmp_path / "ref.csv").write_text("time,value\n0,0\n1\n2,1\n")
    path = scenario_with(tmp_path, "csv", "[events.reference]", "[events.reference]\n")
    text = path.read_text()
    start = text.index("[events.reference]")
    end = text.index("\n[", start + 1)
    path.write_text(text[:start] + '[events.reference]\ntarget = "controller"\nkind = "csv"\nfile = "ref.csv"\n'
                    'column = "value"\n' + text[end:])
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "events.reference.file" in err and "row 3 has too few fields" in err


@pytest.mark.parametrize("content,problem", [("", "cannot be read|no rows|is not a table"),
                                             ("time,plant.theta,controller.u\n", "has no rows"),
                                             ("time,plant.theta,controller.u\n0,0.1,0\n0.001,0.1\n", "row 2"),
                                             ("time,plant.theta,controller.u\n0,0.1,0\n0.001,nan,1\n", "not finite"),
                                             ("time,plant.theta,controller.u\n0,0.1,0\n0,0.1,1\n",
                                              "does not increase")])
def test_hosmc_metrics_refuses_malformed_results(tmp_path, capsys, content, problem):
    path = tmp_path / "result.csv"
    path.write_text(content)
    assert main(["metrics", str(path), "--output", "plant.theta", "--control", "controller.u"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ") and len(err.strip().splitlines()) == 1
    assert any(p in err for p in problem.split("|")), err


def test_a_full_disk_gives_one_line_and_keeps_the_earlier_result(fmu_dir, tmp_path):
    out = tmp_path / "out"
    assert hosmc("run", "T1_pid", "--out", out, "--fmu-dir", fmu_dir).returncode == 0
    before = (out / "result.csv").read_bytes(), (out / "metrics.json").read_bytes()

    def small_files():  # writes past 1 MiB fail with EFBIG, as on a full disk
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))

    done = hosmc("run", "T1_arbfnn", "--out", out, "--fmu-dir", fmu_dir, preexec_fn=small_files)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "could not be written" in lines[0] and "earlier runs in this folder are kept" in lines[0]
    assert ((out / "result.csv").read_bytes(), (out / "metrics.json").read_bytes()) == before
    assert not (out / ".result.csv.partial").exists()


def test_metrics_json_is_strict(fmu_dir, tmp_path):
    out = tmp_path / "out"
    text = (BUILTIN_DIR / "T1_pid.toml").read_text().replace("horizon_s = 10.0", "horizon_s = 0.5")
    (tmp_path / "short.toml").write_text(text)
    assert hosmc("run", tmp_path / "short.toml", "--out", out, "--fmu-dir", fmu_dir).returncode == 0
    raw = (out / "metrics.json").read_text()
    summary = json.loads(raw, parse_constant=lambda c: pytest.fail(f"{c} in metrics.json"))
    assert summary["metrics"]["settling_time_s"] is None and "settling_time_s" in summary["not_finite"]


def test_hosmc_metrics_refuses_values_whose_integrals_overflow(tmp_path, capsys):
    path = tmp_path / "result.csv"
    path.write_text("time,plant.theta,controller.u\n0,1e308,0\n1,-1e308,1\n2,1e308,0\n")
    assert main(["metrics", str(path), "--output", "plant.theta", "--control", "controller.u"]) == 2
    err = capsys.readouterr().err
    assert "column plant.theta" in err and "overflows" in err and len(err.strip().splitlines()) == 1


def test_an_integer_parameter_outside_int32_is_refused_not_wrapped(fmu_dir, tmp_path, capsys):
    assert main(["run", "T1_arbfnn", "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir), "--stop-time", "0.01",
                 "--set", "controller.law=4294967298"]) == 2
    err = capsys.readouterr().err
    assert "--set controller.law" in err and "32-bit" in err


@pytest.mark.parametrize("change,key,words", [
    (("horizon_s = 10.0", "horizon_s = 1e308"), "run.horizon_s", "whole number of steps"),
    (('kind = "step"\ntime_s = 2.5\namplitude = 5.274193548', 'kind = "csv"\nfile = "/dev/zero"\ncolumn = "v"'),
     "events.disturbances[0].file", "not a regular file"),
])
def test_what_would_run_for_ever_is_refused_by_key(tmp_path, capsys, change, key, words):
    """Issue 29 lows: a horizon of 1e308 s (a traceback), a csv signal that is /dev/zero (hung, growing)."""
    path = tmp_path / "s.toml"
    path.write_text((ROOT / "harness" / "config" / "scenarios" / "T1_pid.toml").read_text().replace(*change))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f": {key}: " in err and words in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("option", ["1e308", "inf"])
def test_a_stop_time_beyond_any_run_is_one_line(tmp_path, capsys, option):
    assert main(["run", "T1_pid", "--out", str(tmp_path / "o"), "--stop-time", option]) == 2
    err = capsys.readouterr().err
    assert "--stop-time" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("out", ["", "exists.csv"])
def test_export_ssp_refuses_an_out_it_cannot_write(tmp_path, capsys, out, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exists.csv").write_text("a file\n")
    assert main(["export-ssp", "T1_pid", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == [tmp_path / "exists.csv"]  # nothing written


def test_ctrl_c_twice_abandons_an_fmu_that_hangs_and_keeps_what_was_recorded(fmu_dir, tmp_path):
    """Issue 29, M8: a plant that loops in doStep ignored Ctrl-C; now the first Ctrl-C is noted, the second
    abandons the step in progress, the rows recorded are committed and the exit status is 130."""
    hanging = build_package("tests.fixtures.failing", "failing_slave", "Failing", tmp_path / "Failing.fmu")
    scenario = tmp_path / "hangs.toml"
    scenario.write_text(f"""
[system.fmus.plant]
fmu = "CartPole"
[system.fmus.failing]
fmu = "{hanging}"
[system.fmus.failing.parameters]
mode = 4
fail_at_s = 0.5
[[system.connections]]
from = "plant.theta"
to = "failing.u_in"
[[system.connections]]
from = "failing.out"
to = "plant.F"
[run]
horizon_s = 1.0
order = ["failing", "plant"]
[metrics]
output = "plant.theta"
control = "failing.out"
""")
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "hosmc", "run", str(scenario), "--out", str(out), "--fmu-dir",
                             str(fmu_dir), "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (out / PARTIAL).exists():  # building and starting
            time.sleep(0.1)
        time.sleep(3.0)  # the hang at t = 0.5 s
        assert proc.poll() is None, "it did not hang"
        proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert proc.poll() is None  # the first Ctrl-C waits for the end of a step that never ends
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:  # a hang that outlived the test must not outlive the suite
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "abandoned" in err
    summary = json.loads((out / "metrics.json").read_text())
    assert not summary["completed"] and "abandoned" in summary["error"]
    rows = pd.read_csv(out / "result.csv")
    assert len(rows) == 501 and rows["time"].iloc[-1] == pytest.approx(0.5)


def test_an_fmu_without_a_binary_for_this_machine_is_refused_by_key(fmu_dir, tmp_path, capsys):
    """Issue 29 lows: fmpy's 'Cannot find shared library' came as a traceback."""
    stripped = tmp_path / "NoBinary.fmu"
    with zipfile.ZipFile(fmu_dir / "CartPole.fmu") as source, zipfile.ZipFile(stripped, "w") as dest:
        for item in source.infolist():
            if not item.filename.startswith("binaries/"):
                dest.writestr(item, source.read(item))
    path = tmp_path / "s.toml"
    path.write_text((ROOT / "harness" / "config" / "scenarios" / "T1_pid.toml").read_text().replace(
        'fmu = "CartPole"', f'fmu = "{stripped}"'))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert "system.fmus.plant.fmu" in err and "no binary for this machine" in err and "Traceback" not in err


def test_an_out_folder_that_cannot_be_made_is_one_line_and_exit_1(tmp_path, capsys):
    """Issue 29 lows: a new --out under a read-only mount gave a traceback (here: under a file, which fails
    the same way for root too)."""
    (tmp_path / "a_file").write_text("x")
    assert main(["run", "T1_pid", "--out", str(tmp_path / "a_file" / "out")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "cannot be written" in err and len(err.strip().splitlines()) == 1


def test_runs_that_killed_their_process_keep_the_label_of_their_study(crash_study, fmu_dir, tmp_path):
    """Issue 29 lows: a run that killed its worker was labelled with its scenario's file name, the others with
    the scenario's label: one study, two rows in the summary."""
    done = hosmc("sweep", crash_study / "study.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir, "--workers",
                 "2", "--no-progress")
    assert done.returncode == 0, done.stderr
    runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert runs["label"].nunique() == 1 and (runs["status"] == "failed").sum() == 1
    assert "Warning" not in done.stderr


def test_a_sweep_run_that_hangs_is_timed_out_and_the_study_finishes(fmu_dir, tmp_path):
    """Issue 29, M8: a plant that loops in doStep hung `hosmc sweep` for ever; with --run-timeout its worker is
    killed from outside, the run recorded as timed out, and the others run."""
    build_package("tests.fixtures.failing", "failing_slave", "Failing", tmp_path / "Failing.fmu")
    (tmp_path / "hang.toml").write_text('[system.fmus.dut]\nfmu = "Failing.fmu"\n[system.fmus.dut.parameters]\n'
                                        'fail_at_s = 0.02\n[run]\nhorizon_s = 0.05\nstep_size_s = 0.001\n'
                                        '[metrics]\noutput = "dut.out"\ncontrol = "dut.out"\n')
    (tmp_path / "study.toml").write_text('base = "hang.toml"\n[grid]\n"dut.mode" = [1, 4, 1]\n')
    start = time.monotonic()
    done = hosmc("sweep", tmp_path / "study.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir, "--workers",
                 "2", "--run-timeout", "4", "--no-progress", timeout=300)
    assert done.returncode == 1, done.stderr  # every run failed (on purpose): the study says so, and finishes
    assert "error: every run failed; the most common error, in 2 of 3 runs:" in done.stderr
    runs = pd.read_csv(tmp_path / "out" / "runs.csv").set_index("run")
    assert runs.loc[1, "status"] == "timeout" and "--run-timeout" in runs.loc[1, "error"]
    assert list(runs.loc[[0, 2], "status"]) == ["failed", "failed"]  # mode 1: they fail on purpose, at once
    assert "failing on purpose" in runs.loc[0, "error"] and time.monotonic() - start < 240


def test_six_of_eight_runs_killing_their_workers_still_finish_the_study(crash_study, fmu_dir, tmp_path):
    """Issue 29, H2: with most runs segfaulting their worker, the study must end with every run recorded."""
    (tmp_path / "crash.toml").write_text((crash_study / "crash.toml").read_text())
    (tmp_path / "Crashing.fmu").write_bytes((crash_study / "Crashing.fmu").read_bytes())
    (tmp_path / "study.toml").write_text('base = "crash.toml"\n[grid]\n"dut.crash" = [1, 0, 1, 1, 1, 0, 1, 1]\n')
    done = hosmc("sweep", tmp_path / "study.toml", "--out", tmp_path / "out", "--fmu-dir", fmu_dir, "--workers",
                 "2", "--no-progress", timeout=600)
    assert done.returncode == 0, done.stderr
    runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert list(runs["status"]) == ["failed", "ok", "failed", "failed", "failed", "ok", "failed", "failed"]
    assert runs.loc[runs["status"] == "failed", "error"].str.startswith("run process died").all()


def test_a_tuning_whose_runs_hang_ends_with_each_one_timed_out(fmu_dir, tmp_path):
    """Issue 29, M8, for tune: every trial hangs; each is timed out from outside and the tuning ends."""
    build_package("tests.fixtures.failing", "failing_slave", "Failing", tmp_path / "Failing.fmu")
    scenario = tmp_path / "hang.toml"
    scenario.write_text((ROOT / "harness" / "config" / "scenarios" / "T1_pid.toml").read_text().replace(
        "[system.fmus.plant]", '[system.fmus.hang]\nfmu = "Failing.fmu"\n[system.fmus.hang.parameters]\nmode = 4\n'
        'fail_at_s = 0.01\n\n[system.fmus.plant]', 1).replace('[[system.connections]]\nfrom = "controller.u"',
                                                               '[[system.connections]]\nfrom = "hang.out"\nto = '
                                                               '"plant.F_d"\n\n[[system.connections]]\nfrom = '
                                                               '"controller.u"', 1).replace(
        'order = ["controller", "plant"]', 'order = ["controller", "hang", "plant"]'))
    done = hosmc("tune", scenario, "--out", tmp_path / "t", "--trials", "3", "--batch", "2", "--workers", "2",
                 "--budget-tv", "50", "--run-timeout", "3", "--fmu-dir", fmu_dir, "--no-plots", "--no-progress",
                 timeout=600)
    assert done.returncode == 2, done.stderr  # no trial within the budget: exit 2, with every trial recorded
    trials = pd.read_csv(tmp_path / "t" / "trials.csv")
    assert len(trials) == 3 and (trials["status"] == "failed").all()
    assert trials["error"].str.contains("--run-timeout").all()
