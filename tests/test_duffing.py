"""The second shipped plant, Duffing: physics against scipy, the FMU in fmpy, its error paths, and the
controller on it (generic model) through the scenario that ships with it."""
from __future__ import annotations

import math

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from hosmc.config.scenario import load_scenario
from hosmc.duffing_fmu.dynamics import acceleration
from hosmc.duffing_fmu.parameters import PARAMETERS
from hosmc.errors import SimulationError
from hosmc.runner import run_scenario
from hosmc.studies.metrics import compute_metrics
from tests.conftest import opened

DEFAULTS = {s.name: s.default for s in PARAMETERS}


@pytest.fixture(scope="module")
def duffing_fmu(fmu_dir):
    return fmu_dir / "Duffing.fmu"


def force(t: float) -> float:
    return 3.0 * math.sin(2.0 * t) + (1.0 if t >= 2.0 else 0.0)


def test_the_fmu_agrees_with_solve_ivp(duffing_fmu):
    """Held inputs over 1 ms steps against DOP853 on the same piecewise-constant force."""
    h, steps = 1e-3, 5000
    with opened(duffing_fmu) as slave:
        xs = []
        for k in range(steps):
            slave.set_real([slave.vr("F")], [force(k * h)])
            slave.step(k * h, h)
            xs.append(dict(zip(slave.outputs, slave.read()))["x"])
    state, worst = [DEFAULTS["x_0_m"], DEFAULTS["v_0_m_s"]], 0.0
    for k in range(steps):
        held = force(k * h)
        sol = solve_ivp(lambda t, y: [y[1], acceleration(y[0], y[1], held, DEFAULTS)], (0, h), state,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        state = list(sol.y[:, -1])
        worst = max(worst, abs(state[0] - xs[k]))
    assert worst < 1e-7 and max(abs(x) for x in xs) > 0.2  # it moved


def test_the_physics_is_the_documented_equation():
    p = dict(DEFAULTS)
    x, v, f = 0.3, -0.2, 1.5
    expected = (f - p["stiffness_N_m"] * x - p["hardening_N_m3"] * x ** 3 - p["damping_N_s_m"] * v
                - p["coulomb_N"] * math.tanh(v / p["stribeck_velocity_m_s"])) / p["mass_kg"]
    assert acceleration(x, v, f, p) == pytest.approx(expected, rel=1e-15)


def test_fmpy_validate_and_every_variable_described_with_units(duffing_fmu):
    assert validate_fmu(str(duffing_fmu)) == []
    md = read_model_description(str(duffing_fmu))
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["x"].unit == "m" and by_name["F"].unit == "N" and by_name["hardening_N_m3"].unit == "N/m3"
    assert all(v.description for v in md.modelVariables) and "fallen" in by_name


@pytest.mark.parametrize("name,value,text", [("mass_kg", 0.0, "> 0"), ("coulomb_N", -1.0, ">= 0"),
                                             ("stiffness_N_m", math.nan, "not finite")])
def test_invalid_parameter_is_an_fmi_error_naming_it(duffing_fmu, name, value, text):
    with pytest.raises(SimulationError) as err:
        with opened(duffing_fmu, {name: value}):
            pass
    assert err.value.status == "error" and name in err.value.detail and text in err.value.detail


def test_non_finite_input_is_an_fmi_error_and_keeps_the_state(duffing_fmu):
    with opened(duffing_fmu) as slave:
        slave.step(0.0, 1e-3)
        before = slave.read()
        slave.set_real([slave.vr("F_d")], [math.inf])
        with pytest.raises(SimulationError) as err:
            slave.step(1e-3, 1e-3)
        assert "F_d" in err.value.detail and slave.read() == before


def test_fallen_follows_the_position_limit(duffing_fmu):
    with opened(duffing_fmu, {"position_limit_m": 0.1, "x_0_m": 0.2}) as slave:
        slave.step(0.0, 1e-3)
        assert dict(zip(slave.outputs, slave.read()))["fallen"] == 1.0


def test_the_shipped_tuned_gains_beat_the_default_ones_within_their_smoothness(fmu_dir):
    """duffing_tuned is what `hosmc tune duffing_arbfnn` wrote: lower IAE, TV(u)/s within the start's."""
    scores = {}
    for name in ("duffing_arbfnn", "duffing_tuned"):
        scenario = load_scenario(name)
        result = run_scenario(scenario, fmu_dir)
        assert result.completed and not result.frame["plant.fallen"].any()
        scores[name] = compute_metrics(result.frame, "plant.x", "controller.u")
    start, tuned = scores["duffing_arbfnn"], scores["duffing_tuned"]
    assert tuned["IAE"] < 0.5 * start["IAE"] and tuned["tv_u_per_s"] <= start["tv_u_per_s"]
    assert abs(result.frame["plant.x"].iloc[-1] - result.frame["reference.y_d"].iloc[-1]) < 0.01
