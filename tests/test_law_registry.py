"""The laws' registry: one module per law, the `law` parameter generated from it, laws by name in
scenarios, sweeps, --set and the API, with the same runs as by number."""
from __future__ import annotations

import importlib
import subprocess
import sys

import pandas as pd
import pytest
from fmpy import read_model_description

from hosmc.api import simulate
from hosmc.config.checks import with_item_values
from hosmc.config.scenario import BUILTIN_DIR, load_scenario
from hosmc.errors import ScenarioError
from hosmc.fmu_src.laws import LAWS, law_number, make_controller
from hosmc.fmu_src.parameters import parameter_specs
from hosmc.master.slave import named_variables
from hosmc.studies.sweep import apply


def test_every_law_is_one_module_and_one_row():
    for law in LAWS:
        module = importlib.import_module(f"hosmc.fmu_src.laws.{law.module}")
        cls = getattr(module, law.cls)
        assert cls.law == law.number and cls.__module__ == module.__name__
        assert type(make_controller(2, {"law": law.name})) is cls  # by name as well as by number
    assert [law.number for law in LAWS] == list(range(1, len(LAWS) + 1))


def test_the_law_parameter_is_generated_from_the_registry(controller_fmu, tmp_path):
    """An FMI Enumeration (type Law, one item per registry row) in the default build, an Integer in the build
    for libcosim; both pass fmpy's validation."""
    from fmpy.validation import validate_fmu

    from hosmc.runner import builtin_fmu_path

    spec = next(s for s in parameter_specs(2) if s.name == "law")
    assert (spec.min, spec.max) == (1, len(LAWS))
    md = read_model_description(str(controller_fmu))
    variable = next(v for v in md.modelVariables if v.name == "law")
    assert variable.type == "Enumeration" and int(variable.max) == len(LAWS)
    law_type = next(t for t in md.typeDefinitions if t.name == "Law")
    assert [(i.name, int(i.value)) for i in law_type.items] == [(law.name, law.number) for law in LAWS]
    for law in LAWS:
        assert f"{law.number} = {law.name}" in variable.description
    integer = builtin_fmu_path(tmp_path, "ArbfnnHosmc", 2, enumerations=False)
    assert integer.parent.name == "integer_law"
    assert validate_fmu(str(integer)) == [] == validate_fmu(str(controller_fmu))
    assert next(v for v in read_model_description(str(integer)).modelVariables if v.name == "law").type == "Integer"


def test_names_are_case_insensitive_and_unknown_ones_list_the_choices():
    assert law_number("pid") == 3 and law_number("ESO-STA") == 6 and law_number(2) == 2
    for bad in ("ESO", 7, True, 0):
        with pytest.raises(ValueError) as err:
            law_number(bad)
        assert "1 = 'ARBFNN-CROSMC'" in str(err.value)


def test_a_scenario_may_name_its_law_and_a_wrong_name_is_refused_by_key(tmp_path, controller_fmu):
    """A law by name stays a name in the scenario; the FMU's Enumeration items give its number (the harness
    knows no law table of its own)."""
    text = (BUILTIN_DIR / "T1_arbfnn.toml").read_text()
    (tmp_path / "named.toml").write_text(text.replace("\nlaw = 1\n", '\nlaw = "drosmc"\n'))
    named = load_scenario(tmp_path / "named.toml")
    assert named.fmu("controller").parameters["law"] == "drosmc"
    variables = {"controller": named_variables(controller_fmu), "plant": {}}
    assert with_item_values(named, variables).fmu("controller").parameters["law"] == 2
    (tmp_path / "bad.toml").write_text(text.replace("\nlaw = 1\n", '\nlaw = "SMC"\n'))
    with pytest.raises(ScenarioError) as err:
        with_item_values(load_scenario(tmp_path / "bad.toml"), variables)
    assert err.value.key == "system.fmus.controller.parameters.law" and "SMC" in str(err.value)
    assert "2 = 'DROSMC'" in str(err.value)  # the choices, read from the model description


def test_a_sweep_may_vary_the_law_by_name():
    scenario = apply({"run": 0, "sample": 0, "seed": 0, "scenario": "T1_arbfnn", "controller.law": "STA"},
                     BUILTIN_DIR)
    assert scenario.fmu("controller").parameters["law"] == "STA"  # resolved against the FMU when it runs


@pytest.mark.integration
def test_a_law_by_name_runs_exactly_as_by_number(fmu_dir):
    by_name = simulate("T1_arbfnn", parameters={"controller.law": "DROSMC"}, stop_time=1.0, fmu_dir=fmu_dir)
    by_number = simulate("T1_arbfnn", parameters={"controller.law": 2}, stop_time=1.0, fmu_dir=fmu_dir)
    pd.testing.assert_frame_equal(by_name, by_number)
    with pytest.raises(ScenarioError, match="nope"):
        simulate("T1_arbfnn", parameters={"controller.law": "nope"}, stop_time=0.01, fmu_dir=fmu_dir)


@pytest.mark.integration
def test_set_takes_a_laws_name_on_the_command_line(fmu_dir, tmp_path):
    done = subprocess.run([sys.executable, "-m", "hosmc", "run", "T1_arbfnn", "--set", "controller.law=PID",
                           "--stop-time", "0.5", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    bad = subprocess.run([sys.executable, "-m", "hosmc", "run", "T1_arbfnn", "--set", "controller.k_1=abc",
                          "--stop-time", "0.5", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "k_1" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.integration
def test_every_law_runs_after_the_first_instances_folder_is_gone(controller_fmu):
    """A host that removes an FMU's extracted folder keeps its modules cached: a law first used by a later
    instance must not need that folder (the slave imports every law at load). In a fresh process."""
    script = f"""
import math
from tests.conftest import opened
with opened({str(controller_fmu)!r}, {{"law": 1}}, name="first") as s:
    s.step(0.0, 0.001)
for number in (2, 3, 4, 5, 6):
    with opened({str(controller_fmu)!r}, {{"law": number, "r": 1}}, name=f"law{{number}}") as s:
        s.step(0.0, 0.001)
        assert all(math.isfinite(v) for v in s.read())
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          cwd=str(__import__("tests.conftest").conftest.ROOT))
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]
