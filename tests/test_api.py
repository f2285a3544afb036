"""The Python API (`import hosmc`): the same frame as `hosmc run`, parameters and times like an edited
scenario, the project's exception classes."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pandas as pd
import pytest

import hosmc
from hosmc.scoring import compute_metrics
from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def test_simulate_returns_the_frame_hosmc_run_writes(fmu_dir, tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text((ROOT / "harness" / "scenarios" / "T1_arbfnn.toml").read_text()
                        .replace("horizon_s = 10.0", "horizon_s = 0.5"))
    frame = hosmc.simulate(scenario, fmu_dir=fmu_dir)
    done = subprocess.run([sys.executable, "-m", "hosmc", "run", str(scenario), "--out", str(tmp_path / "out"),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr
    written = pd.read_csv(tmp_path / "out" / "result.csv", float_precision="round_trip")
    assert len(frame) == 501 and frame.equals(written)
    assert hosmc.metrics(frame) == compute_metrics(frame)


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
