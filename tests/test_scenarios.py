"""Scenario files: the built-ins load, and a malformed file is refused naming the file and the key."""
import copy
import tomllib

import pytest

from hosmc.config.scenario import builtin_scenarios, load_scenario, parse_scenario
from hosmc.errors import ScenarioError
from hosmc.fmu_common.signals import Sine, Step
from hosmc.runner import run_scenario

T1 = tomllib.loads(builtin_scenarios()[0].read_text())


def test_the_builtin_scenarios_load():
    names = sorted(p.stem for p in builtin_scenarios())
    tables = sorted(f"T{t}_{c}" for t in (1, 2, 3, 4) for c in ("arbfnn", "drsmc", "pid"))
    assert names == sorted(tables + ["duffing_arbfnn", "duffing_tuned"])
    for path in builtin_scenarios():
        s = load_scenario(path)
        assert s.run.step_size_s == 0.001 and s.run.horizon_s == 10.0
        assert s.table in (1, 2, 3, 4) if path.stem in tables else s.fmu("plant").fmu == "Duffing"
    t2 = load_scenario("T2_arbfnn")
    assert isinstance(t2.reference.signal, Sine) and isinstance(t2.disturbances[0].signal, Step)
    assert t2.disturbances[0].signal.time_s == 5.0


def broken(mutate):
    data = copy.deepcopy(T1)
    mutate(data)
    return data


@pytest.mark.parametrize("mutate,key", [
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d["run"].update(step_size="1ms"), "run.step_size"),
    (lambda d: d["run"].update(step_size_s="1ms"), "run.step_size_s"),
    (lambda d: d["run"].update(step_size_s=-0.001), "run.step_size_s"),
    (lambda d: d["run"].update(horizon_s=10.0005), "run.horizon_s"),
    (lambda d: d["run"].update(algorithm="euler"), "run.algorithm"),
    (lambda d: d["system"]["fmus"]["plant"].pop("fmu"), "system.fmus.plant.fmu"),
    (lambda d: d["system"]["fmus"]["plant"].update(fmu="plant.zip"), "system.fmus.plant.fmu"),
    (lambda d: d["system"]["connections"][0].update(to="ctrl.x[1]"), "system.connections[0].to"),
    (lambda d: d["system"]["connections"][1].update(via="x"), "system.connections[1].via"),
    (lambda d: d["events"]["disturbances"][0].update(amplitud=1.0), "events.disturbances[0].amplitud"),
    (lambda d: d["events"]["disturbances"][0].update(kind="square"), "events.disturbances[0].kind"),
    (lambda d: d["events"]["disturbances"][0].pop("time_s"), "events.disturbances[0].time_s"),
    (lambda d: d["events"]["reference"].update(target="nobody"), "events.reference.target"),
    (lambda d: d["events"].update(noise=[{"target": "controller.x[1]", "std": -1.0, "seed": 1}]),
     "events.noise[0].std"),
    (lambda d: d["system"]["fmus"]["controller"]["parameters"].update(k_2="fast()"),
     "system.fmus.controller.parameters.k_2"),
    (lambda d: d["metrics"].update(output="plant"), "metrics.output"),
    (lambda d: d["run"].update(order=["plant"]), "run.order"),
])
def test_malformed_scenario_is_refused_naming_the_key(mutate, key):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(broken(mutate), "bad.toml", builtin_scenarios()[0].parent)
    assert err.value.key == key and err.value.file == "bad.toml"
    assert "bad.toml" in str(err.value) and key in str(err.value)


@pytest.mark.parametrize("mutate,key", [
    (lambda d: d["system"]["fmus"]["controller"]["parameters"].update(k_9=1.0),
     "system.fmus.controller.parameters.k_9"),
    (lambda d: d["system"]["connections"][0].update(to="controller.x[7]"), "system.connections[0].to"),
    (lambda d: d["system"]["fmus"]["controller"]["parameters"].update(k_2="fast"),  # a name, but k_2 is a Real
     "system.fmus.controller.parameters.k_2"),
    (lambda d: d["system"]["fmus"]["controller"]["parameters"].update(law="fast"),  # no such item
     "system.fmus.controller.parameters.law"),
])
def test_names_unknown_to_the_fmu_are_refused(fmu_dir, mutate, key):
    scenario = parse_scenario(broken(mutate), "bad.toml", builtin_scenarios()[0].parent)
    with pytest.raises(ScenarioError) as err:
        run_scenario(scenario, fmu_dir)
    assert err.value.key == key


def test_syntax_errors_and_missing_files(tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text("[run\nhorizon_s = 1")
    with pytest.raises(ScenarioError, match="x.toml"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot be read"):
        load_scenario(tmp_path / "missing.toml")


def test_csv_and_table_signals(tmp_path):
    (tmp_path / "d.csv").write_text("time,tau\n0,0\n1,2\n")
    data = broken(lambda d: d["events"]["disturbances"][0].update(kind="csv", file="d.csv", column="tau"))
    for k in ("time_s", "amplitude"):
        data["events"]["disturbances"][0].pop(k)
    s = parse_scenario(data, str(tmp_path / "s.toml"), tmp_path)
    assert s.disturbances[0].signal.derivative(0.5, 0) == 1.0 and s.disturbances[0].signal.derivative(0.5, 1) == 2.0
    data["events"]["disturbances"][0]["column"] = "nope"
    with pytest.raises(ScenarioError, match="events.disturbances\\[0\\].file"):
        parse_scenario(data, str(tmp_path / "s.toml"), tmp_path)


def test_fmu_readmes_list_every_variable(controller_fmu, plant_fmu, fmu_dir):
    from fmpy import read_model_description

    from tests.conftest import ROOT

    for fmu, readme in ((controller_fmu, "fmu_src/README.md"), (plant_fmu, "plant_fmu/README.md"),
                        (fmu_dir / "Duffing.fmu", "duffing_fmu/README.md")):
        text = (ROOT / readme).read_text()
        for v in read_model_description(str(fmu)).modelVariables:
            assert f"| `{v.name}` |" in text, f"{readme} lacks {v.name}"
