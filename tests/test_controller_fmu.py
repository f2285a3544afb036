"""The controller FMU built for real with pythonfmu, run in fmpy: model description, numbers against the
core, state rollback and serialization, error paths, tunable changes, n at build time, fmpy's CLI."""
from __future__ import annotations

import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pandas as pd
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from hosmc.builder.package import build_controller
from hosmc.errors import SimulationError
from hosmc.fmu_src import make_controller
from hosmc.fmu_src.parameters import default_values
from tests.conftest import ROOT, opened, sine_reference

H = 1e-3


def inputs(slave, n=2):
    return [slave.vr(f"x[{i + 1}]") for i in range(n)] + [slave.vr(f"yd[{i + 1}]") for i in range(n + 1)]


def drive(slave, steps, start=0, n=2):
    """Step the FMU on a deterministic input sequence; returns all outputs after each step."""
    vrs = inputs(slave, n)
    rows = []
    for k in range(start, start + steps):
        t = k * H
        measured = ([0.1 * math.cos(3 * t), -0.3 * math.sin(3 * t)] + [0.0] * n)[:n]
        slave.set_real(vrs, measured + sine_reference(t, n + 1, 0.05))
        slave.step(t, H)
        rows.append(slave.read())
    return rows


def test_fmpy_validate_reports_no_problems(controller_fmu):
    assert validate_fmu(str(controller_fmu)) == []


def test_model_description_is_complete(controller_fmu):
    md = read_model_description(str(controller_fmu))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert not md.coSimulation.needsExecutionTool
    assert float(md.defaultExperiment.stepSize) == 0.001
    assert all(v.description for v in md.modelVariables)
    names = {v.name: v for v in md.modelVariables}
    assert {"x[1]", "x[2]", "yd[1]", "yd[2]", "yd[3]", "u", "g_hat", "saturated"} <= set(names)
    assert names["nom_cart_mass_kg"].unit == "kg" and names["zeta_pole"].unit == "1/s"
    assert int(names["r"].min) == 1 and int(names["r"].max) == 4 and names["law"].variability == "fixed"
    assert names["k_2"].variability == "tunable" and names["saturated"].variability == "discrete"
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    assert {u.variable.name for u in md.outputs} == outputs
    assert {u.variable.name for u in md.initialUnknowns} == outputs
    root = ET.fromstring(zipfile.ZipFile(controller_fmu).read("modelDescription.xml"))
    assert {u.get("dependencies") for u in root.iter("Unknown")} == {""}  # no direct feedthrough


def test_defaults_are_the_papers_t1_arbfnn_gains(controller_fmu):
    md = read_model_description(str(controller_fmu))
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert (start["law"], start["r"], start["alpha_0"], start["lambda_0"], start["lambda_I"]) == (1, 2, 0.5, 1.25, 1)
    assert (start["gamma_f"], start["gamma_g"], start["gamma_delta"], start["k_1"], start["k_2"]) == \
        (0.8, 0.75, 1.0, 100.0, 150.0)


@pytest.mark.parametrize("params", [{}, {"law": 2, "r": 3, "k_3": 40.0}, {"law": 3}, {"surface_variant": 1},
                                    {"law": 4, "r": 1, "k_1": 10.0}, {"law": 5}, {"law": 6, "r": 1, "k_1": 5.0}])
def test_fmu_outputs_equal_the_core_called_in_process(controller_fmu, params):
    with opened(controller_fmu, params) as slave:
        fmu_rows = drive(slave, 300)
        names = slave.outputs
    values = default_values(2)
    values.update(params)
    core = make_controller(2, values)
    for k, row in enumerate(fmu_rows):
        t = k * H
        out = core.step([0.1 * math.cos(3 * t), -0.3 * math.sin(3 * t)], sine_reference(t, 3, 0.05), H)
        assert row[names.index("u")] == out.u
        assert row[names.index("g_hat")] == out.g_hat and row[names.index("s_0")] == out.s[0]


def test_state_rollback_reproduces_the_outputs(controller_fmu):
    with opened(controller_fmu) as slave:
        drive(slave, 100)
        state = slave.get_state()
        first = drive(slave, 50, start=100)
        slave.set_state(state)
        again = drive(slave, 50, start=100)
        slave.free_state(state)
    assert first == again
    assert len({row[0] for row in first}) > 10  # the outputs really moved


def test_serialized_state_continues_identically_in_a_fresh_instance(controller_fmu):
    with opened(controller_fmu, {"k_2": 120.0}) as a:
        drive(a, 150)
        data = a.serialize_state(a.get_state())
        reference = drive(a, 50, start=150)
    with opened(controller_fmu, name="fresh") as b:  # defaults: the state carries the parameters too
        b.set_state(b.deserialize_state(data))
        continued = drive(b, 50, start=150)
    assert continued == reference
    assert b"W_f" in data and b"varsigma_hat" in data  # weights and estimator are in the state


@pytest.mark.parametrize("variable,bad", [("x[1]", math.nan), ("x[2]", math.inf), ("yd[3]", -math.inf)])
def test_non_finite_input_gives_fmi_error_naming_the_variable(controller_fmu, variable, bad):
    with opened(controller_fmu) as slave:
        good = drive(slave, 10)
        saved = slave.get_state()
        slave.set_real([slave.vr(variable)], [bad])
        with pytest.raises(SimulationError) as err:
            slave.step(10 * H, H)
        assert err.value.status == "error" and err.value.function == "fmi2DoStep"
        assert variable in err.value.detail and str(bad) in err.value.detail
        after = slave.read()  # allowed in the Error state, for diagnosis
        assert after == good[-1] and all(math.isfinite(v) for v in after)  # last good output, never NaN
        with pytest.raises(SimulationError, match="not allowed in state Error"):
            slave.step(10 * H, H)  # FMI 2.0: after an error the instance steps no more...
        slave.set_state(saved)  # ...until a state saved before is restored (or it is reset)
        resumed = drive(slave, 5, start=10)
    with opened(controller_fmu) as clean:
        drive(clean, 10)
        assert drive(clean, 5, start=10) == resumed


@pytest.mark.parametrize("name,value,text", [
    ("r", 0, "must be >= 1"), ("k_1", -5.0, "must be >= 0"), ("g_min", 0.0, "must be > 0"),
    ("g_max", 0.1, "below g_max"), ("gamma_g", -1.0, "must be > 0"), ("rbf_per_dim", 0, "must be >= 1"),
    ("lambda_I", math.nan, "not finite"),
])
def test_invalid_parameter_gives_fmi_error_at_initialization(controller_fmu, name, value, text):
    with pytest.raises(SimulationError) as err:
        with opened(controller_fmu, {name: value}):
            pass
    assert err.value.function == "fmi2ExitInitializationMode" and err.value.status == "error"
    assert text in err.value.detail
    assert (name in err.value.detail) or (name == "g_max" and "g_min" in err.value.detail)


def test_tunable_gain_change_applies_and_an_invalid_one_is_refused(controller_fmu):
    with opened(controller_fmu) as slave:
        drive(slave, 20)
        slave.set_value("k_2", 60.0)
        changed = drive(slave, 1, start=20)
        with pytest.raises(SimulationError) as err:  # refused by the fmi2SetReal itself, nothing changed
            slave.set_value("k_2", -1.0)
        assert err.value.function == "fmi2SetReal(k_2)" and "must be >= 0" in err.value.detail
        assert "k_2" in err.value.detail and "previous values kept" in err.value.detail
        kept = drive(slave, 1, start=22)
    values = default_values(2)
    core = make_controller(2, values)
    for k in range(20):
        t = k * H
        core.step([0.1 * math.cos(3 * t), -0.3 * math.sin(3 * t)], sine_reference(t, 3, 0.05), H)
    core.retune({"k_2": 60.0})
    t = 20 * H
    assert changed[0][0] == core.step([0.1 * math.cos(3 * t), -0.3 * math.sin(3 * t)], sine_reference(t, 3, 0.05), H).u
    assert math.isfinite(kept[0][0])


@pytest.mark.integration
def test_system_order_is_chosen_at_build_time(tmp_path):
    fmu = build_controller(tmp_path, n=3)
    assert validate_fmu(str(fmu)) == []
    names = {v.name for v in read_model_description(str(fmu)).modelVariables}
    assert {"x[3]", "yd[4]", "lambda_1", "rbf_lo[3]"} <= names and "x[4]" not in names
    with opened(fmu, {"nominal_model": 0, "g_0": 1.0}) as slave:
        rows = drive(slave, 20, n=3)
    assert all(math.isfinite(v) for row in rows for v in row)


def test_runs_from_the_fmpy_command_line_with_the_example_input(controller_fmu, tmp_path):
    out = tmp_path / "out.csv"
    done = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(controller_fmu),
                           "--input-file", str(ROOT / "fmu_src" / "example_input.csv"), "--output-file", str(out),
                           "--stop-time", "0.5"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    result = pd.read_csv(out)
    assert len(result) == 501 and np.isfinite(result["u"]).all()
    example = pd.read_csv(ROOT / "fmu_src" / "example_input.csv")
    core = make_controller(2, default_values(2))
    first = core.step([example["x[1]"][0], example["x[2]"][0]], [0.0, 0.0, 0.0], 0.001)
    assert result["u"][1] == pytest.approx(first.u, rel=1e-12)  # the output after the first step is u(t_0)


def test_builds_with_different_n_coexist_in_one_process(tmp_path, controller_fmu):
    """Each build ships its slave and core under names of its own: a cached n = 3 module must not leak."""
    fmu3 = build_controller(tmp_path, n=3)
    with opened(fmu3, {"nominal_model": 0, "g_0": 1.0}, name="three") as three, \
            opened(controller_fmu, name="two") as two:
        rows3 = drive(three, 5, n=3)
        rows2 = drive(two, 5, n=2)
    assert len(three.real_outputs) == len(two.real_outputs)
    assert "x[3]" in three.variables and "x[3]" not in two.variables
    assert all(math.isfinite(v) for v in rows3[-1] + rows2[-1])


def test_builtin_fmus_are_rebuilt_when_their_sources_changed(tmp_path, controller_fmu):
    from hosmc.builder.package import is_current
    from hosmc.runner import builtin_fmu_path

    stale = tmp_path / "ArbfnnHosmc.fmu"
    with zipfile.ZipFile(controller_fmu) as src, zipfile.ZipFile(stale, "w") as dst:
        for item in src.infolist():  # the same FMU, but its entry module named for other sources
            name = item.filename.replace("resources/ArbfnnHosmc_", "resources/ArbfnnHosmc_old")
            dst.writestr(name, src.read(item))
    assert is_current(controller_fmu) and not is_current(stale)
    assert builtin_fmu_path(tmp_path, "ArbfnnHosmc", None) == stale and is_current(stale)


def test_building_after_loading_the_same_fmu_in_process(tmp_path, controller_fmu):
    with opened(controller_fmu) as slave:  # its slave module is now in sys.modules
        drive(slave, 2)
        rebuilt = build_controller(tmp_path, n=2)
    assert validate_fmu(str(rebuilt)) == []


@pytest.mark.parametrize("params,name", [({"eps": 1e308}, "eps"), ({"surface_pole": 1e200}, "surface_pole"),
                                         ({"law": 6, "eso_bandwidth": 1e200}, "eso_bandwidth")])
def test_a_parameter_whose_power_overflows_is_refused_by_name(controller_fmu, params, name):
    """Found by hypothesis: eps = 1e308 overflowed eps^2 at initialization with an OverflowError's text."""
    from hosmc.errors import SimulationError
    from tests.conftest import opened

    with pytest.raises(SimulationError) as err:
        with opened(controller_fmu, params):
            pass
    assert f"parameter {name} = " in err.value.detail and "overflows" in err.value.detail


def test_a_huge_value_of_an_unused_parameter_is_no_error(controller_fmu):
    from tests.conftest import opened

    with opened(controller_fmu, {"eso_bandwidth": 1e308}) as slave:  # the default law has no observer
        slave.step(0.0, 0.001)
        assert all(math.isfinite(v) for v in slave.read())


def test_a_nominal_model_that_cannot_be_computed_is_refused_by_name(controller_fmu):
    """Found by fuzzing the law in process: a half-length of 5e-324 made g_n(0) a division by zero."""
    from hosmc.errors import SimulationError
    from tests.conftest import opened

    with pytest.raises(SimulationError) as err:
        with opened(controller_fmu, {"nominal_model": 1, "nom_pole_mass_kg": 5.0, "nom_half_length_m": 5e-324}):
            pass
    assert "parameter nom_half_length_m = " in err.value.detail and "cannot be computed" in err.value.detail
