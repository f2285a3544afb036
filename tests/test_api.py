"""The Python API (`import hosmc`): the same frame as `hosmc run`, parameters and times like an edited
scenario, the project's exception classes."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pandas as pd
import pytest

import hosmc
from hosmc.studies.metrics import compute_metrics
from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def test_simulate_returns_the_frame_hosmc_run_writes(fmu_dir, tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text((ROOT / "harness" / "config" / "scenarios" / "T1_arbfnn.toml").read_text()
                        .replace("horizon_s = 10.0", "horizon_s = 0.5"))
    frame = hosmc.simulate(scenario, fmu_dir=fmu_dir)
    done = subprocess.run([sys.executable, "-m", "hosmc", "run", str(scenario), "--out", str(tmp_path / "out"),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr
    written = pd.read_csv(tmp_path / "out" / "result.csv", engine="python")  # exact floats
    assert len(frame) == 501 and frame.equals(written)
    assert hosmc.metrics(frame) == compute_metrics(frame, "plant.theta", "controller.u")  # the frame knows its columns
    with pytest.raises(ValueError, match="scenario="):  # a frame read from disk does not: no pendulum is assumed
        hosmc.metrics(written)
    assert hosmc.metrics(written, scenario=scenario) == hosmc.metrics(frame)


def test_parameters_and_times_equal_the_edited_scenario(fmu_dir):
    base = hosmc.load_scenario("T1_pid")
    edited = replace(base, run=replace(base.run, horizon_s=0.4, step_size_s=0.002),
                     fmus=tuple(replace(f, parameters={**f.parameters, "kp": 80.0}) if f.name == "controller" else f
                                for f in base.fmus))
    by_api = hosmc.simulate("T1_pid", parameters={"controller.kp": 80.0}, stop_time=0.4, step_size=0.002,
                            fmu_dir=fmu_dir)
    assert by_api.equals(hosmc.simulate(edited, fmu_dir=fmu_dir)) and len(by_api) == 201
    lean = hosmc.simulate("T1_pid", stop_time=0.1, record=["plant.theta"], fmu_dir=fmu_dir)
    assert "plant.theta" in lean and "plant.x_cart" not in lean


def test_errors_are_the_projects_exception_classes(fmu_dir):
    with pytest.raises(hosmc.ScenarioError, match="names no parameter of an instance"):
        hosmc.simulate("T1_pid", parameters={"nosuch.k": 1.0}, fmu_dir=fmu_dir)
    with pytest.raises(hosmc.ScenarioError, match="law"):
        hosmc.simulate("T1_pid", parameters={"controller.law": 2.5}, fmu_dir=fmu_dir)
    with pytest.raises(hosmc.SimulationError) as err:  # a plant parameter made invalid while stepping
        hosmc.simulate("T1_pid", parameters={"plant.max_internal_step_s": 1e-12}, stop_time=0.01, fmu_dir=fmu_dir)
    assert isinstance(err.value.frame, pd.DataFrame)


def test_build_keeps_every_order_in_one_folder(tmp_path):
    controller, plant = hosmc.build(tmp_path, n=3)
    assert controller == tmp_path / "n3" / "ArbfnnHosmc.fmu" and plant == tmp_path / "CartPole.fmu"
    assert controller.exists() and plant.exists()


def hosmc_cli(*args):
    return subprocess.run([sys.executable, "-m", "hosmc", *map(str, args)], capture_output=True, text=True,
                          timeout=1800, cwd=ROOT)


def test_run_options_equal_the_edited_scenario(fmu_dir, tmp_path):
    done = hosmc_cli("run", "T1_pid", "--out", tmp_path / "cli", "--fmu-dir", fmu_dir, "--set", "controller.kp=80",
                     "--set", "controller.ki=5", "--stop-time", "0.4", "--step-size", "0.002",
                     "--record", "plant.theta")
    assert done.returncode == 0, done.stderr
    written = pd.read_csv(tmp_path / "cli" / "result.csv", engine="python")
    expected = hosmc.simulate("T1_pid", parameters={"controller.kp": 80, "controller.ki": 5}, stop_time=0.4,
                              step_size=0.002, record=["plant.theta"], fmu_dir=fmu_dir)
    assert len(written) == 201 and written.equals(expected)
    units = __import__("json").loads((tmp_path / "cli" / "metrics.json").read_text())["units"]
    assert units["plant.theta"] == "rad" and units["plant.F"] == "N" and set(units) == set(written.columns)


def test_a_run_in_which_the_plant_falls_says_so_and_exits_3(fmu_dir, tmp_path):
    done = hosmc_cli("run", "T1_pid", "--out", tmp_path, "--fmu-dir", fmu_dir, "--set", "controller.kp=0",
                     "--set", "controller.kd=0", "--set", "controller.ki=0", "--stop-time", "3")
    assert done.returncode == 3, done.stderr
    verdict = [line for line in done.stderr.splitlines() if line.startswith("verdict:")]
    assert len(verdict) == 1 and "plant.fallen became true at t = " in verdict[0]
    summary = __import__("json").loads((tmp_path / "metrics.json").read_text())
    assert summary["completed"] and summary["verdict"]["fell"] and 0 < summary["verdict"]["at_s"] < 3


def test_list_names_the_built_ins_and_the_laws():
    done = hosmc_cli("list")
    assert done.returncode == 0 and "T1_arbfnn" in done.stdout and "montecarlo_uncertainty" in done.stdout
    assert "6 = ESO-STA" in done.stdout and "CartPole" in done.stdout


def test_a_mistyped_sweep_key_is_refused_before_any_run(fmu_dir, tmp_path, capsys):
    from hosmc.cli import main

    sweep = tmp_path / "typo.toml"
    sweep.write_text('base = "T1_arbfnn"\n[grid]\n"controller.k_22" = [1.0, 2.0]\n')
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {sweep}: grid.controller.k_22: ") and "has no parameter 'k_22'" in err
    assert not (tmp_path / "out" / "runs.jsonl").exists()


def test_a_build_is_shared_by_every_out_folder(tmp_path):
    import os

    env = {**os.environ, "HOSMC_FMU_DIR": str(tmp_path / "cache")}
    for out in ("one", "two"):
        done = subprocess.run([sys.executable, "-m", "hosmc", "run", "T1_pid", "--out", str(tmp_path / out),
                               "--stop-time", "0.1"], capture_output=True, text=True, timeout=1800, cwd=ROOT, env=env)
        assert done.returncode == 0, done.stderr
        if out == "one":
            built = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.fmu")}
    assert set(built) == {"ArbfnnHosmc.fmu", "CartPole.fmu"}
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cache").glob("*.fmu")} == built  # not rebuilt
    assert not list(tmp_path.glob("one/fmus")) and not list((tmp_path / "cache").glob(".*partial*"))


def test_long_commands_show_progress_with_an_eta_and_no_dask_noise(fmu_dir, tmp_path):
    small = ROOT / "tests" / "sweeps" / "small.toml"
    done = hosmc_cli("sweep", small, "--out", tmp_path / "sweep", "--fmu-dir", fmu_dir, "--workers", "2",
                     "--progress")
    assert done.returncode == 0, done.stderr
    assert "sweep: 100%" in done.stderr and "8/8" in done.stderr and "<" in done.stderr  # tqdm: elapsed<ETA
    assert "distributed." not in done.stderr and "Traceback" not in done.stderr
    run = hosmc_cli("run", "T1_pid", "--out", tmp_path / "run", "--fmu-dir", fmu_dir, "--progress")
    assert run.returncode == 0 and "ETA" in run.stderr and "real time" in run.stderr
    quiet = hosmc_cli("run", "T1_pid", "--out", tmp_path / "quiet", "--fmu-dir", fmu_dir, "--stop-time", "0.1",
                      "--no-progress")
    assert quiet.returncode == 0 and "ETA" not in quiet.stderr


def test_run_plot_writes_the_response_figure(fmu_dir, tmp_path):
    done = hosmc_cli("run", "T1_drsmc", "--out", tmp_path, "--fmu-dir", fmu_dir, "--stop-time", "3", "--plot")
    assert done.returncode == 0, done.stderr
    png = (tmp_path / "response.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_a_failed_build_leaves_no_fmu_behind(tmp_path, monkeypatch):
    from hosmc.builder.package import BuildError, build_plant

    monkeypatch.setenv("CC", "false")  # a compiler that fails: the binary cannot be built
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(BuildError, match="C compiler|compiling"):
        build_plant(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_one_interpreter_under_two_names_shares_its_builds(tmp_path, monkeypatch):
    """python, python3 and python3.11 are one interpreter: the same build digest and the same cache folder,
    so processes started by different names never rebuild each other's FMUs."""
    import os
    import sys

    from hosmc.api import default_fmu_dir
    from hosmc.builder.package import _digest

    alias = tmp_path / "python-alias"
    os.symlink(os.path.realpath(sys.executable), alias)
    monkeypatch.delenv("HOSMC_FMU_DIR", raising=False)
    before = (_digest("hosmc.plant_fmu", "CartPole", {}, True)[1], default_fmu_dir())
    monkeypatch.setattr(sys, "executable", str(alias))
    assert (_digest("hosmc.plant_fmu", "CartPole", {}, True)[1], default_fmu_dir()) == before
