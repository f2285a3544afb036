"""The `hosmc` command line through subprocess, as a user meets it (exit status included: processes that
load our FMUs must exit cleanly)."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hosmc.config.scenario import BUILTIN_DIR as ROOT_SCENARIOS
from hosmc.studies.reproduce import SETTLING_VARIANT, TABLE_COLUMNS, figure_name

HANG_GUARD_S = 1800  # catches a hang, never measures speed: a loaded 2-core CI machine may be many times slower

pytestmark = pytest.mark.integration  # the command line through subprocess


def hosmc(*args, timeout=HANG_GUARD_S):
    return subprocess.run([sys.executable, "-m", "hosmc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_version_and_help_with_examples():
    done = hosmc("--version")
    assert done.returncode == 0 and done.stdout.startswith("hosmc ")
    for command in ("build", "run", "reproduce", "metrics"):
        helped = hosmc(command, "--help")
        assert helped.returncode == 0 and "example" in helped.stdout and f"hosmc {command}" in helped.stdout


def test_build(tmp_path):
    done = hosmc("build", "--out", tmp_path, "--n", 3)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "ArbfnnHosmc.fmu").exists() and (tmp_path / "CartPole.fmu").exists()


def test_run_then_metrics(tmp_path, fmu_dir):
    done = hosmc("run", "T1_arbfnn", "--out", tmp_path, "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "metrics.json").read_text())
    frame = pd.read_csv(tmp_path / "result.csv")
    assert summary["completed"] and len(frame) == 10001 and summary["step_size_s"] == 0.001
    again = hosmc("metrics", tmp_path / "result.csv", "--json")
    assert again.returncode == 0
    assert json.loads(again.stdout)["IAE"] == pytest.approx(summary["metrics"]["IAE"], rel=1e-12)
    assert f"IAE = {summary['metrics']['IAE']:.6g}" in done.stdout


def test_a_malformed_scenario_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[system.fmus.plant]\nfmu = "CartPole"\ncolour = 1\n')
    done = hosmc("run", bad, "--out", tmp_path / "o")
    assert done.returncode == 2 and "bad.toml: system.fmus.plant.colour: unknown key" in done.stderr


def test_a_run_that_fails_midway_writes_what_it_has(tmp_path, fmu_dir):
    scenario = tmp_path / "fails.toml"
    scenario.write_text("""
[system.fmus.controller]
fmu = "ArbfnnHosmc"
[system.fmus.plant]
fmu = "CartPole"
[[system.connections]]
from = "plant.theta"
to = "controller.x[1]"
[[system.connections]]
from = "controller.u"
to = "plant.F"
[run]
horizon_s = 1.0
[events.reference]
target = "controller"
kind = "constant"
value = 0.0
[[events.disturbances]]
target = "controller.x[2]"
kind = "csv"
file = "nan.csv"
column = "value"
""")
    (tmp_path / "nan.csv").write_text("time,value\n0,0\n0.3,0\n0.3,nan\n1,nan\n")
    done = hosmc("run", scenario, "--out", tmp_path / "o", "--fmu-dir", fmu_dir)
    assert done.returncode == 2
    assert "controller: fmi2DoStep returned error at t = 0.3 s" in done.stderr and "x[2] = nan" in done.stderr
    frame = pd.read_csv(tmp_path / "o" / "result.csv")
    summary = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert len(frame) == 301 and not summary["completed"] and summary["stopped_at_s"] == pytest.approx(0.3)


def test_reproduce_writes_the_tables_and_figures(tmp_path, fmu_dir):
    done = hosmc("reproduce", "--out", tmp_path, "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stderr
    tables = pd.read_csv(tmp_path / "tables.csv")
    assert list(tables.columns[:len(TABLE_COLUMNS)]) == TABLE_COLUMNS
    assert tables["completed"].all()
    variant = tables["algorithm"] == SETTLING_VARIANT[0]
    assert (~variant).sum() == 12  # the paper's twelve runs, plus the variant where the paper's law does not settle
    for table in (1, 2, 3, 4):
        assert (tmp_path / figure_name(table)).stat().st_size > 10_000
        here = tables[tables["table"] == table]
        paper_law = here[~variant[here.index]].iloc[2]
        assert variant[here.index].any() == (not paper_law["settled"])
        if not paper_law["settled"]:
            assert f"{paper_law['algorithm']}: final offset" in done.stdout and "does NOT settle" in done.stdout
            assert here[variant[here.index]].iloc[0]["settled"]  # the zeta variant does
        rows = here[~variant[here.index]].set_index("algorithm")
        drsmc, arbfnn = rows.index[1], rows.index[2]
        assert rows.loc[drsmc, "tv_u_per_s"] >= 100 * rows.loc[arbfnn, "tv_u_per_s"]  # chattering removed
    assert "not comparable in absolute terms" in done.stdout and "ordering" in done.stdout


def test_real_time_mode_paces_and_reports_latency(tmp_path, fmu_dir):
    scenario = tmp_path / "short.toml"
    scenario.write_text(open(ROOT_SCENARIOS / "T1_arbfnn.toml").read().replace("horizon_s = 10.0", "horizon_s = 0.4"))
    start = time.perf_counter()
    done = hosmc("run", scenario, "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--real-time", "--rt-factor", "1")
    wall = time.perf_counter() - start
    assert done.returncode == 0, done.stderr
    rt = json.loads((tmp_path / "o" / "metrics.json").read_text())["real_time"]
    assert wall >= 0.4 and rt["factor"] == 1.0 and rt["overruns"] >= 0
    assert 0 < rt["do_step_us"]["p50"] <= rt["do_step_us"]["p99"] <= rt["do_step_us"]["max"]
    assert "deadline overruns" in done.stdout


def test_ctrl_c_writes_the_partial_results(tmp_path, fmu_dir):
    scenario = tmp_path / "long.toml"
    scenario.write_text(open(ROOT_SCENARIOS / "T1_arbfnn.toml").read().replace("horizon_s = 10.0", "horizon_s = 500.0"))
    proc = subprocess.Popen([sys.executable, "-m", "hosmc", "run", str(scenario), "--out", str(tmp_path / "o"),
                             "--fmu-dir", str(fmu_dir), "--progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:  # wait until the run is really stepping
        time.sleep(0.5)
        if (tmp_path / "o").exists() and time.time() > deadline - 57:
            break
    time.sleep(1.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    frame = pd.read_csv(tmp_path / "o" / "result.csv")
    summary = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert len(frame) > 100 and not summary["completed"] and "Ctrl-C" in summary["error"]
    assert frame["time"].iloc[-1] == pytest.approx(summary["stopped_at_s"])


def test_sweep_command(tmp_path, fmu_dir):
    small = Path(__file__).resolve().parent / "sweeps" / "small.toml"
    done = hosmc("sweep", small, "--out", tmp_path, "--fmu-dir", fmu_dir, "--workers", "1", "--no-progress")
    assert done.returncode == 0, done.stderr
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert len(runs) == 8 and (runs["status"] == "ok").all() and (tmp_path / "distributions.png").exists()
    assert "ARBFNN-C2SMC: 4 runs, 0 failed, 0 fell" in done.stdout


def test_compare_runs_every_law_on_every_table(tmp_path, fmu_dir):
    done = hosmc("compare", "--out", tmp_path, "--fmu-dir", fmu_dir, "--workers", "2", "--no-search")
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(tmp_path / "compare.csv")
    assert len(table) == 40 and {"PID", "DrSMC", "ARBFNN-CrSMC", "STA", "QC-HOSM", "ESO-STA", "ARBFNN-zeta",
                                 "ARBFNN-leakage"} <= set(table["law"])
    assert (table["status"] == "ok").all() and (tmp_path / "tradeoff.png").stat().st_size > 10_000
