"""What a new user meets first (issue: metrics that follow the scenario, wiring checked by unit and
completeness, every mistake answered with the fix): each through the command line or the API, as a user
would meet it."""
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

import hosmc
from hosmc.config.scenario import BUILTIN_DIR, load_scenario, parse_scenario, read_toml
from hosmc.errors import ScenarioError
from hosmc.runner import prepare_run

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parent.parent


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hosmc", *map(str, args)], capture_output=True, text=True,
                          timeout=900, cwd=cwd)


def test_metrics_follow_the_scenario_not_the_pendulum(fmu_dir, tmp_path):
    summary = hosmc.run("duffing_arbfnn", tmp_path / "d", stop_time=2.0, fmu_dir=fmu_dir)
    assert summary["metrics_columns"] == {"output": "plant.x", "control": "controller.u", "settle_band": 0.02}
    done = cli("metrics", tmp_path / "d" / "result.csv", "--json")  # no option: metrics.json names the columns
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["IAE"] == pytest.approx(summary["metrics"]["IAE"], rel=1e-12)
    alone = tmp_path / "alone.csv"
    alone.write_text((tmp_path / "d" / "result.csv").read_text())
    refused = cli("metrics", alone)
    assert refused.returncode == 2 and "--scenario" in refused.stderr and "Traceback" not in refused.stderr
    named = cli("metrics", alone, "--scenario", "duffing_arbfnn", "--json")
    assert named.returncode == 0 and json.loads(named.stdout) == json.loads(done.stdout)
    frame = hosmc.simulate("duffing_arbfnn", stop_time=2.0, fmu_dir=fmu_dir)
    assert hosmc.metrics(frame)["IAE"] == pytest.approx(summary["metrics"]["IAE"], rel=1e-12)
    with pytest.raises(ValueError, match="scenario="):
        hosmc.metrics(pd.read_csv(alone))


def _third_order(tmp_path: Path, listed: bool = False) -> Path:
    """A third-order controller on the pendulum with x[3] left out (the pendulum has no third state)."""
    text = (BUILTIN_DIR / "T1_arbfnn.toml").read_text().replace('fmu = "ArbfnnHosmc"', 'fmu = "ArbfnnHosmc"\nn = 3')
    text = text.replace("nominal_model = 1", "nominal_model = 0").replace("lambda_0 = 1.25\n", "").replace(
        "lambda_I = 1.0\n", "")
    if listed:
        text += '\n[system]\nunconnected = ["controller.x[3]"]\n'
    path = tmp_path / ("listed.toml" if listed else "third.toml")
    path.write_text(text)
    return path


def test_an_unconnected_measurement_is_refused_unless_listed(fmu_dir, tmp_path):
    with pytest.raises(ScenarioError) as err:
        prepare_run(load_scenario(_third_order(tmp_path)), fmu_dir)
    assert err.value.key == "system.connections" and "controller.x[3]" in err.value.message
    assert "system.unconnected" in err.value.message
    assert prepare_run(load_scenario(_third_order(tmp_path, listed=True)), fmu_dir).execution is not None


def test_connections_between_declared_units_must_agree(fmu_dir):
    data = read_toml(BUILTIN_DIR / "T1_pid.toml")
    data["system"]["connections"].append({"from": "plant.x_cart", "to": "plant.tau_d"})  # m into N.m
    scenario = parse_scenario(data, "units.toml", BUILTIN_DIR)
    scenario = replace(scenario, disturbances=())  # tau_d is driven by the connection alone
    with pytest.raises(ScenarioError) as err:
        prepare_run(scenario, fmu_dir)
    assert err.value.key == "system.connections[3]" and " m " in err.value.message and "N.m" in err.value.message
    data["system"]["connections"][-1]["units_differ"] = True
    meant = replace(parse_scenario(data, "units.toml", BUILTIN_DIR), disturbances=())
    assert prepare_run(meant, fmu_dir).execution is not None  # the controller is unit-free: u into N passes


@pytest.mark.parametrize("args,where,hint", [
    (["--set", "controller.k2=300"], "(command line): --set controller.k2:", "did you mean 'k_2'"),
    (["--set", "controller.n=3"], "(command line): --set controller.n:", "build argument"),
    (["--set", "controller.law=SMC"], "(command line): --set controller.law:", "2 = 'DROSMC'"),
    (["--step-size", "-1"], "(command line): --step-size:", "positive"),
    (["--stop-time", "0.0105"], "(command line): --stop-time:", "whole number of steps"),
])
def test_a_mistake_is_blamed_where_it_was_made(fmu_dir, tmp_path, args, where, hint):
    done = cli("run", "T1_arbfnn", "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--stop-time", "0.01", *args)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {where}") and hint in line, line


def test_a_mistyped_name_gets_the_nearest_ones_and_the_listing_command(tmp_path):
    done = cli("run", "T1_arbfn", cwd=tmp_path)
    assert done.returncode == 2 and "'T1_arbfnn'" in done.stderr and "hosmc list" in done.stderr
    sweep = tmp_path / "reversed.toml"
    sweep.write_text('base = "T1_arbfnn"\nsamples = 2\n[random]\n"plant.pole_mass_kg" = { uniform = [0.4, 0.1] }\n')
    done = cli("sweep", sweep, "--out", tmp_path / "s", "--workers", "1")
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "reversed" in done.stderr


def test_params_lists_every_variable_of_an_fmu(fmu_dir):
    done = cli("params", "ArbfnnHosmc", "--fmu-dir", fmu_dir, "--json")
    assert done.returncode == 0, done.stderr
    rows = {r["name"]: r for r in json.loads(done.stdout)}
    assert rows["k_2"]["causality"] == "parameter" and rows["k_2"]["min"] == "0.0" and rows["k_2"]["description"]
    assert rows["nominal_model"]["start"] == "0"  # the controller assumes no plant unless told
    assert "3 = PID" in rows["law"]["items"] and rows["x[1]"]["causality"] == "input"
    assert all(r["description"] for r in rows.values())
    by_file = cli("params", fmu_dir / "CartPole.fmu", "--causality", "input")
    assert by_file.returncode == 0 and "tau_d" in by_file.stdout and "N.m" in by_file.stdout
    wrong = cli("params", "Cartpole", "--fmu-dir", fmu_dir)
    assert wrong.returncode == 2 and "'CartPole'" in wrong.stderr


def test_the_papers_scenarios_name_their_nominal_model():
    for path in BUILTIN_DIR.glob("T*.toml"):
        assert load_scenario(path).fmu("controller").parameters["nominal_model"] == 1, path.name


def test_max_overruns_ends_a_run_that_is_not_real_time(fmu_dir, tmp_path):
    done = cli("run", "T1_arbfnn", "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--stop-time", "1",
               "--real-time", "--rt-factor", "1000", "--max-overruns", "5")
    assert done.returncode == 4, done.stderr
    summary = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert not summary["completed"] and "--max-overruns" in summary["error"]
    alone = cli("run", "T1_arbfnn", "--out", tmp_path / "p", "--fmu-dir", fmu_dir, "--max-overruns", "5")
    assert alone.returncode == 2 and "--real-time" in alone.stderr


def test_a_step_reference_is_scored_as_a_step_response(fmu_dir, tmp_path):
    """python-control's definitions, from the step's instant, stated with their band; equal to step_info on
    the run's own rows."""
    import control

    data = read_toml(BUILTIN_DIR / "duffing_arbfnn.toml")
    data["events"]["reference"] = {"target": "controller", "kind": "step", "time_s": 1.0, "amplitude": 0.5}
    data["events"].pop("disturbances", None)
    data["run"]["horizon_s"] = 8.0
    scenario = parse_scenario(data, str(tmp_path / "step.toml"), BUILTIN_DIR)
    summary = hosmc.run(scenario, tmp_path / "s", fmu_dir=fmu_dir)
    m = summary["metrics"]
    rows = pd.read_csv(tmp_path / "s" / "result.csv")
    on = rows["time"] + 1e-9 >= 1.0
    info = control.step_info(rows["plant.x"][on].to_numpy(), rows["time"][on].to_numpy() - 1.0, yfinal=0.5)
    assert m["step_overshoot_percent"] == pytest.approx(info["Overshoot"], rel=1e-9)
    assert m["step_rise_time_s"] == pytest.approx(info["RiseTime"], abs=1e-9)
    assert m["step_settling_time_s"] == pytest.approx(info["SettlingTime"], abs=1e-9)
    assert m["step_settling_band"] == 0.02 and summary["metrics_columns"]["step"] == [1.0, 0.0, 0.5]
    printed = cli("metrics", tmp_path / "s" / "result.csv", "--json")
    assert json.loads(printed.stdout)["step_rise_time_s"] == m["step_rise_time_s"]


def test_a_controller_without_a_reference_is_refused_unless_listed(fmu_dir):
    data = read_toml(BUILTIN_DIR / "T1_pid.toml")
    del data["events"]["reference"]
    with pytest.raises(ScenarioError) as err:
        prepare_run(parse_scenario(data, "noref.toml", BUILTIN_DIR), fmu_dir)
    assert err.value.key == "events.reference" and "controller.yd[1]" in err.value.message
    data["system"]["unconnected"] = ["controller.yd[1]", "controller.yd[2]", "controller.yd[3]"]
    assert prepare_run(parse_scenario(data, "noref.toml", BUILTIN_DIR), fmu_dir).execution is not None


def test_the_ssp_export_says_how_a_gauss_seidel_scenario_runs_and_names_identifiers(fmu_dir, tmp_path):
    import xml.etree.ElementTree as ET
    import zipfile

    done = cli("export-ssp", "T1_arbfnn", "--out", tmp_path / "t1.ssp", "--fmu-dir", fmu_dir)
    assert done.returncode == 0, done.stderr
    assert "Gauss-Seidel" in done.stderr and 'run.algorithm = "jacobi"' in done.stderr
    ssd = ET.fromstring(zipfile.ZipFile(tmp_path / "t1.ssp").read("SystemStructure.ssd"))
    names = [ssd.get("name")] + [e.get("name") for e in ssd.iter() if e.tag.endswith("}System")]
    assert names == ["T1_ARBFNN_C2SMC", "T1_ARBFNN_C2SMC"] and all(n.isidentifier() for n in names)
