"""The controller on any order: defaults valid for every n and r, a surface given by its pole, non-Hurwitz
coefficients refused naming them and their roots, a build of one order never replaced by another, metrics that
follow the scenario's connections."""
from __future__ import annotations

import math
import subprocess

import pytest
from fmpy import read_model_description

import hosmc
from hosmc.builder.package import build_controller
from hosmc.config.scenario import parse_scenario
from hosmc.errors import ScenarioError, SimulationError
from hosmc.fmu_src.parameters import default_values, surface_coefficients, validate
from hosmc.runner import builtin_fmu_path
from tests.conftest import opened
from tests.test_binary import Unpacked, host  # noqa: F401 (the C host fixture)


@pytest.fixture(scope="module")
def orders(tmp_path_factory):
    folder = tmp_path_factory.mktemp("orders")
    return {n: hosmc.build(folder, n=n)[0] for n in (1, 2, 3, 4)}


@pytest.mark.integration
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_every_order_initializes_and_steps_with_its_defaults(orders, n):
    with opened(orders[n]) as slave:  # no parameter set at all
        vrs = [slave.vr(f"x[{i + 1}]") for i in range(n)]
        for k in range(100):
            slave.set_real(vrs, [0.05 * math.cos(0.01 * k)] + [0.0] * (n - 1))
            slave.step(k * 1e-3, 1e-3)
            assert all(math.isfinite(v) for v in slave.read())


@pytest.mark.integration
def test_the_n3_build_initializes_with_its_defaults_in_a_c_host(orders, host, tmp_path):  # noqa: F811
    fmu = Unpacked(orders[3], tmp_path / "n3")
    done = subprocess.run([str(host), str(fmu.binary), fmu.guid, fmu.uri, "inst", "setup", "enter", "exit",
                           "step=0,0.001", f"getr={fmu.vr['u']}", "free"], capture_output=True, text=True, timeout=120,
                          env={})
    assert done.returncode == 0 and "exit 0" in done.stdout and "step=0,0.001 0" in done.stdout, done.stderr


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("r", [1, 2, 3, 4])
def test_defaults_are_valid_for_every_order_and_sliding_order(n, r):
    assert validate({**default_values(n), "r": r}, n) == []


def test_the_old_n4_surface_is_refused_naming_its_coefficients_and_roots():
    values = {**default_values(4), "lambda_0": 1.25, "lambda_1": 1.0, "lambda_2": 1.0, "lambda_I": 1.0}
    problems = [str(p) for p in validate(values, 4)]
    assert len(problems) == 1 and "is not Hurwitz" in problems[0]
    assert "lambda_0 = 1.25, lambda_1 = 1.0, lambda_2 = 1.0, lambda_I = 1.0" in problems[0]
    assert "0.312+1.01j" in problems[0]  # the unstable pair the review found (+0.31 +- 1.01j)
    assert validate({**values, "surface_pole": 2.0}, 4) == []  # one knob puts every pole at -2


def test_a_filter_chain_that_is_not_hurwitz_is_refused():
    problems = [str(p) for p in validate({**default_values(2), "r": 3, "alpha_1": 0.0}, 2)]
    assert len(problems) == 1 and "filter polynomial" in problems[0] and "0+0.707j" in problems[0]


def test_the_surface_pole_gives_the_binomial_coefficients():
    assert surface_coefficients({"surface_pole": 2.0, "lambda_0": 9.0, "lambda_1": 9.0, "lambda_I": 9.0}, 3) == \
        ([12.0, 6.0], 8.0)  # (p + 2)^3 = p^3 + 6 p^2 + 12 p + 8


@pytest.mark.integration
def test_a_non_hurwitz_surface_is_an_fmi_error_at_initialization(orders):
    with pytest.raises(SimulationError) as err:
        with opened(orders[4], {"lambda_0": 1.25, "lambda_1": 1.0, "lambda_2": 1.0}):
            pass
    assert err.value.function == "fmi2ExitInitializationMode" and "not Hurwitz" in err.value.detail


@pytest.mark.integration
def test_a_build_for_one_order_is_never_replaced_by_another(tmp_path):
    fmu = build_controller(tmp_path, n=3)
    before = fmu.read_bytes()
    with pytest.raises(ScenarioError) as err:
        builtin_fmu_path(tmp_path, "ArbfnnHosmc", 2)
    assert "built for n = 3" in str(err.value) and "needs n = 2" in str(err.value)
    assert fmu.read_bytes() == before
    assert "x[3]" in {v.name for v in read_model_description(str(fmu)).modelVariables}


def test_metrics_follow_the_connections_when_the_scenario_has_no_metrics_section(tmp_path):
    data = {"system": {"fmus": {"ctrl": {"fmu": "ArbfnnHosmc"}, "rig": {"fmu": "CartPole"}},
                       "connections": [{"from": "rig.theta", "to": "ctrl.x[1]"}, {"from": "ctrl.u", "to": "rig.F"}]}}
    scenario = parse_scenario(data, "mine.toml", tmp_path)
    assert (scenario.metrics.output, scenario.metrics.control) == ("rig.theta", "ctrl.u")


def test_the_rbf_width_follows_the_operating_ranges_when_it_is_zero():
    from hosmc.fmu_src.laws import make_controller
    from hosmc.fmu_src.rbf import RbfLayer, width_from_ranges

    assert width_from_ranges([-1.0, -1.0], [1.0, 1.0]) == 2.0  # the pendulum's: its default width
    assert width_from_ranges([-3.0, -0.5], [3.0, 0.5]) == 6.0
    auto, fixed = (RbfLayer([-3.0, -0.5], [3.0, 0.5], 5, w) for w in (0.0, 6.0))
    assert (auto.activations([0.4, 0.1]) == fixed.activations([0.4, 0.1])).all()
    default, ranged = (make_controller(2, {"rbf_width": w}) for w in (2.0, 0.0))
    x, yd = [0.1, -0.2], [0.0, 0.0, 0.0]
    assert [default.step(x, yd, 1e-3).u for _ in range(20)] == [ranged.step(x, yd, 1e-3).u for _ in range(20)]
