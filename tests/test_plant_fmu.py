"""The plant: physics against the nominal model, the FMU against scipy and its reference CSV, energy,
variable steps, state rollback, error paths."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from hosmc.errors import SimulationError
from hosmc.fmu_src.nominal import CartPoleModel
from hosmc.plant_fmu.dynamics import CartPoleParams, disturbance_torque_N_m, dynamics, energy, rk4_advance
from tests.conftest import ROOT, opened
from tests.plant_reference import INITIAL, inputs_at, reference

NOMINAL = CartPoleParams(cart_mass_kg=1.0, pole_mass_kg=0.1, half_length_m=0.5, pivot_damping_N_m_s=0.0)


def run_plant(slave, steps_s, parameters_sampled=True, start_s=0.0):
    """Step the plant over the given communication steps with inputs_at(t); returns [theta] after each."""
    vrs = [slave.vr(n) for n in ("F", "tau_d", "F_d")]
    t, thetas, times = start_s, [], []
    for h in steps_s:
        slave.set_real(vrs, list(inputs_at(t)))
        slave.step(t, h)
        t += h
        times.append(t)
        thetas.append(slave.read()[slave.outputs.index("theta")])
    return np.array(times), np.array(thetas)


@pytest.mark.parametrize("theta,omega,force", [(0.0, 0.0, 1.0), (0.3, -1.0, 5.0), (-1.2, 2.0, -3.0)])
def test_with_nominal_parameters_the_plant_reduces_to_the_controllers_model(theta, omega, force):
    model = CartPoleModel()
    rate = dynamics(0.0, (0.0, 0.0, theta, omega), (force, 0.0, 0.0), NOMINAL)
    assert rate[3] == pytest.approx(model.f([theta, omega]) + model.g([theta, omega]) * force, rel=1e-12)


def test_true_plant_matches_the_stated_uncertainty():
    true = CartPoleParams()
    g0 = dynamics(0, (0, 0, 0, 0), (1.0, 0, 0), true)[3] - dynamics(0, (0, 0, 0, 0), (0.0, 0, 0), true)[3]
    assert g0 == pytest.approx(0.918, abs=1e-3) and CartPoleModel().g([0, 0]) == pytest.approx(1.463, abs=1e-3)
    slope = dynamics(0, (0, 0, 1e-6, 0), (0, 0, 0), true)[3] / 1e-6
    assert slope == pytest.approx(13.9, abs=0.05)
    alpha = dynamics(0, (0, 0, 0, 0), (0, disturbance_torque_N_m(50.0, true), 0), true)[3]
    assert alpha == pytest.approx(50.0, rel=1e-12)  # the disturbance torque maps D rad/s^2 exactly


def test_fmpy_validate_reports_no_problems(plant_fmu):
    assert validate_fmu(str(plant_fmu)) == []
    md = read_model_description(str(plant_fmu))
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["theta"] == "rad" and units["F"] == "N" and units["tau_d"] == "N.m" and units["cart_mass_kg"] == "kg"
    assert all(v.description for v in md.modelVariables)
    assert md.coSimulation.canHandleVariableCommunicationStepSize and md.coSimulation.canGetAndSetFMUstate


def test_fmu_agrees_with_solve_ivp_within_1e_6_rad_over_10_s(plant_fmu):
    with opened(plant_fmu, {"theta_0_rad": INITIAL[2]}) as slave:
        times, thetas = run_plant(slave, [1e-3] * 10000)
    assert np.max(np.abs(thetas - reference(times)[:, 2])) < 1e-6
    assert np.max(np.abs(thetas)) > 2.0  # the pole fell and swung: a demanding trajectory


def test_variable_communication_steps_agree_too(plant_fmu):
    pattern = [0.5 / 100] * 40 + [0.5 / 250] * 125 + [0.5 / 40] * 20  # each block ends on a segment end
    steps = pattern * 4
    with opened(plant_fmu, {"theta_0_rad": INITIAL[2]}) as slave:
        times, thetas = run_plant(slave, steps)
    assert np.max(np.abs(thetas - reference(times)[:, 2])) < 1e-6


def test_fmu_matches_the_shipped_reference_result(plant_fmu):
    expected = pd.read_csv(ROOT / "plant_fmu" / "reference_result.csv")
    with opened(plant_fmu, {"theta_0_rad": INITIAL[2]}) as slave:
        times, thetas = run_plant(slave, [1e-3] * 10000)
    assert np.max(np.abs(thetas[9::10] - expected["theta"].to_numpy()[1:])) < 1e-6


def test_energy_is_conserved_without_damping_or_input():
    p = CartPoleParams(pivot_damping_N_m_s=0.0)
    state, e0 = (0.0, 0.0, 0.1, 0.0), energy((0.0, 0.0, 0.1, 0.0), p)
    drift, swing = 0.0, 0.0
    for k in range(10000):
        state = rk4_advance(k * 1e-3, state, (0.0, 0.0, 0.0), p, 1e-3, 1e-3)
        drift = max(drift, abs(energy(state, p) - e0))
        swing = max(swing, abs(state[2]))
    scale = p.pole_mass_kg * p.gravity_m_s2 * p.half_length_m * 2  # the potential energy range of the pole
    assert drift / scale < 1e-6 and swing > 3.0


def test_fmu_energy_through_fmpy(plant_fmu):
    p = CartPoleParams(pivot_damping_N_m_s=0.0)
    with opened(plant_fmu, {"pivot_damping_N_m_s": 0.0}) as slave:
        e0 = energy((0, 0, 0.1, 0), p)
        worst = 0.0
        for k in range(10000):
            slave.step(k * 1e-3, 1e-3)
            out = dict(zip(slave.outputs, slave.read()))
            state = (out["x_cart"], out["v_cart"], out["theta"], out["omega"])
            worst = max(worst, abs(energy(state, p) - e0))
    assert worst / (2 * p.pole_mass_kg * p.gravity_m_s2 * p.half_length_m) < 1e-6


def test_rollback_and_serialization(plant_fmu):
    with opened(plant_fmu) as slave:
        run_plant(slave, [1e-3] * 100)
        state = slave.get_state()
        data = slave.serialize_state(state)
        first = run_plant(slave, [1e-3] * 300, start_s=0.1)[1]
        slave.set_state(state)  # back in time: from here the steps start at 0.1 s again
        again = run_plant(slave, [1e-3] * 300, start_s=0.1)[1]
    with opened(plant_fmu, {"cart_mass_kg": 9.0}, name="fresh") as fresh:
        fresh.set_state(fresh.deserialize_state(data))
        continued = run_plant(fresh, [1e-3] * 300, start_s=0.1)[1]
    assert np.array_equal(first, again) and np.array_equal(first, continued)


def test_fallen_flag(plant_fmu):
    with opened(plant_fmu, {"theta_0_rad": 0.3, "fall_limit_rad": 0.5}) as slave:
        flags = []
        for k in range(1000):
            slave.step(k * 1e-3, 1e-3)
            out = dict(zip(slave.outputs, slave.read()))
            flags.append((abs(out["theta"]) > 0.5, out["fallen"] == 1.0))
    assert all(a == b for a, b in flags) and any(a for a, _ in flags)


@pytest.mark.parametrize("name,value,text", [("cart_mass_kg", 0.0, "> 0"), ("half_length_m", -1.0, "> 0"),
                                             ("gravity_m_s2", math.nan, "not finite"),
                                             ("max_internal_step_s", 0.0, "> 0")])
def test_invalid_parameter_is_an_fmi_error_naming_it(plant_fmu, name, value, text):
    with pytest.raises(SimulationError) as err:
        with opened(plant_fmu, {name: value}):
            pass
    assert err.value.status == "error" and name in err.value.detail and text in err.value.detail


@pytest.mark.parametrize("name,value", [("F", math.nan), ("tau_d", math.inf), ("F_d", -math.inf)])
def test_non_finite_input_is_an_fmi_error_and_keeps_the_state(plant_fmu, name, value):
    with opened(plant_fmu) as slave:
        slave.step(0.0, 1e-3)
        before = slave.read()
        slave.set_real([slave.vr(name)], [value])
        with pytest.raises(SimulationError) as err:
            slave.step(1e-3, 1e-3)
        assert err.value.status == "error" and name in err.value.detail
        assert slave.read() == before


def test_a_state_that_becomes_non_finite_is_refused(plant_fmu):
    with opened(plant_fmu) as slave:
        slave.set_real([slave.vr("F")], [1e308])
        with pytest.raises(SimulationError) as err:
            for k in range(10):
                slave.step(k * 1e-3, 1e-3)
        assert "became" in err.value.detail
        assert all(math.isfinite(v) for v in slave.read())
