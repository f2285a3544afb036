"""The fast paths, each against the slow path it replaces: the binary's direct binding (buffers and step,
against the ablation build whose every call goes through the Python adapter) and the harness's compiled calls
(against ctypes). Same numbers, same errors; and the fast paths really are the ones taken."""
from __future__ import annotations

import gc
import sys
from dataclasses import replace

import pytest
from fmpy.fmi2 import fmi2LastSuccessfulTime

from benchmarks.ctypes_calls import CtypesBinding
from hosmc.builder.package import CONTROLLER, PLANT_NAME, build_package
from hosmc.config.scenario import load_scenario
from hosmc.errors import SimulationError
from hosmc.master import calls
from hosmc.runner import run_scenario

from .conftest import opened


def short(name: str, horizon_s: float = 3.0):
    scenario = load_scenario(name)
    return replace(scenario, run=replace(scenario.run, horizon_s=horizon_s))


def python_slave(class_name: str, instance_name: str):
    """The pythonfmu slave object behind an instance of this process (the FMUs run in this interpreter)."""
    gc.collect()  # a reset leaves the previous slave object to the collector
    found = [o for o in gc.get_objects() if type(o).__name__ == class_name and o.instance_name == instance_name]
    assert len(found) == 1, found
    return found[0]


@pytest.fixture(scope="module")
def ablation_fmus(tmp_path_factory) -> dict[str, str]:
    """Both FMUs built without the direct binding (HOSMC_NO_BINDING): every call through the adapter."""
    out = tmp_path_factory.mktemp("ablation")
    return {CONTROLLER: str(build_package("hosmc.fmu_src", "arbfnn_hosmc_slave", CONTROLLER,
                                               out / "ArbfnnHosmc.fmu", {"n": 2}, binding=False)),
            PLANT_NAME: str(build_package("hosmc.plant_fmu", "cart_pole_slave", PLANT_NAME, out / "CartPole.fmu",
                                          binding=False))}


@pytest.mark.integration
@pytest.mark.parametrize("scenario", ["T3_arbfnn", "T2_drsmc"])
def test_the_direct_binding_gives_the_numbers_of_the_adapters_calls(fmu_dir, ablation_fmus, scenario):
    fast_scenario = short(scenario)
    fast = run_scenario(fast_scenario, fmu_dir).frame
    slow_scenario = replace(fast_scenario, fmus=tuple(replace(f, fmu=ablation_fmus[f.fmu]) for f in fast_scenario.fmus))
    slow = run_scenario(slow_scenario, fmu_dir).frame
    assert len(fast) == 3001 and fast.equals(slow)


def test_the_ablation_build_serves_no_binding(ablation_fmus, monkeypatch):
    with opened(ablation_fmus[CONTROLLER], name="ablation") as slave:
        python = python_slave("ArbfnnHosmc", "ablation")
        seen = []
        original = python.set_real
        monkeypatch.setattr(python, "set_real", lambda *a: (seen.append(a), original(*a))[1])
        slave.set_real([slave.vr("x[1]")], [0.2])
        assert len(seen) == 1 and python._x[0] == 0.2


@pytest.mark.parametrize("scenario", ["T1_arbfnn", "T4_pid"])
def test_compiled_calls_give_the_numbers_of_ctypes(fmu_dir, scenario):
    assert calls.compiled().__module__.endswith("_fmi_calls")  # the one call path is the compiled one
    fast = run_scenario(short(scenario), fmu_dir).frame
    slow = run_scenario(short(scenario), fmu_dir, calls_kind=CtypesBinding).frame
    assert fast.equals(slow)


def test_inputs_and_outputs_never_enter_python_but_parameters_do(controller_fmu, monkeypatch):
    with opened(controller_fmu, name="slots") as slave:
        python = python_slave("ArbfnnHosmc", "slots")
        seen = []
        for method in ("set_real", "get_real"):
            original = getattr(python, method)
            monkeypatch.setattr(python, method, lambda *a, _m=method, _f=original: (seen.append(_m), _f(*a))[1])
        slave.set_real([slave.vr("x[1]"), slave.vr("yd[1]")], [0.2, 0.05])
        slave.step(0.0, 0.001)
        outputs = dict(zip(slave.outputs, slave.read()))
        assert seen == []  # all three calls served by the binary from the buffers
        assert outputs["e"] == pytest.approx(0.15) and python._x[0] == 0.2
        slave.set_value("k_2", 140.0)  # a parameter: through pythonfmu, whole
        slave.set_real([slave.vr("x[1]"), slave.vr("k_1")], [0.1, 90.0])  # mixed: through pythonfmu, whole
        assert seen == ["set_real", "set_real"] and python._x[0] == 0.1 and python._pending["k_1"] == 90.0
        assert slave._fmu.getReal([slave.vr("k_1"), slave.vr("u")])[0] == 90.0
        assert seen[-1] == "get_real"


def test_the_step_is_the_binarys_own_call_and_reports_the_last_successful_time(plant_fmu, monkeypatch):
    with opened(plant_fmu, name="stepper") as slave:
        python = python_slave("CartPole", "stepper")
        callers = []
        original = python.do_step
        monkeypatch.setattr(python, "do_step",
                            lambda t, h: (callers.append(sys._getframe(1).f_code.co_name), original(t, h))[1])
        for k in range(3):
            slave.step(k * 0.01, 0.01)
        assert callers == ["_direct_step"] * 3  # not pythonfmu's own DoStep
        assert slave._fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.03)


def test_a_reset_binds_the_new_slaves_slots(controller_fmu):
    with opened(controller_fmu, name="reset") as slave:
        fresh = slave.read()
        slave.set_real([slave.vr("x[1]")], [0.3])
        slave.step(0.0, 0.001)
        assert slave.read() != fresh
        slave.release()
        slave.instantiate(0.0, 10.0, {})  # fmi2Reset: pythonfmu makes a new slave object
        assert slave.read() == fresh
        slave.set_real([slave.vr("x[1]")], [0.3])
        assert python_slave("ArbfnnHosmc", "reset")._x[0] == 0.3  # the new object's slot, not the old one's


@pytest.mark.parametrize("native", [True, False])
def test_both_call_paths_refuse_wrong_input_counts_and_report_fmu_errors(controller_fmu, native):
    with opened(controller_fmu, name="errors", calls_kind=None if native else CtypesBinding) as slave:
        send = slave.input_sender([slave.vr("x[1]"), slave.vr("x[2]")])
        with pytest.raises(ValueError, match="2 value references but 1 values"):
            send([0.1])
        send([float("nan"), 0.0])
        with pytest.raises(SimulationError) as err:
            slave.step(0.25, 0.001)
        assert (err.value.function, err.value.status, err.value.time_s) == ("fmi2DoStep", "error", 0.25)
        assert "x[1]" in err.value.detail and "nan" in err.value.detail


def test_a_closed_instance_says_so_instead_of_calling_freed_memory(plant_fmu):
    with opened(plant_fmu, name="closed") as slave:
        slave.step(0.0, 0.01)
    for call in (lambda: slave.step(0.01, 0.01), slave.read, lambda: slave.set_real([0], [1.0])):
        with pytest.raises(SimulationError, match="not initialised"):
            call()
