"""The controller-plant loop run in-process from the cores, with no FMI: the reference the co-simulation
must match (same step, same hold, same order: Gauss-Seidel with the controller first) and the speed limit
the benchmarks compare against.
"""
from __future__ import annotations

import pandas as pd

from hosmc.config.scenario import Scenario
from hosmc.fmu_src.laws import make_controller
from hosmc.fmu_src.parameters import default_values
from hosmc.master.execution import frozen_heap
from hosmc.plant_fmu.dynamics import CartPoleParams, rk4_advance
from hosmc.plant_fmu.parameters import PARAMETERS as PLANT_PARAMETERS
from hosmc.plant_fmu.parameters import PHYSICAL

_LOOP = {("plant.theta", "controller.x[1]"), ("plant.omega", "controller.x[2]"), ("controller.u", "plant.F")}


def run_inprocess(scenario: Scenario) -> pd.DataFrame:
    """time, plant.theta, plant.omega, plant.x_cart, plant.v_cart, controller.u, reference.y_d: as the Recorder."""
    names = {f.name: f for f in scenario.fmus}
    if set(names) != {"controller", "plant"} or set(scenario.connections) != _LOOP or scenario.noise \
            or scenario.parameter_changes or scenario.run.algorithm != "gauss-seidel" \
            or tuple(scenario.run.order or ("controller", "plant")) != ("controller", "plant") \
            or any(d.target not in ("plant.tau_d", "plant.F_d") for d in scenario.disturbances) \
            or scenario.run.decimation or (scenario.reference and scenario.reference.target != "controller"):
        raise ValueError("run_inprocess covers the benchmark loop only: controller then plant (Gauss-Seidel), "
                         "theta/omega -> x[1]/x[2], u -> F, disturbances on tau_d/F_d, no noise or decimation")
    n = names["controller"].n or 2
    values = default_values(n)
    values.update(names["controller"].parameters)
    controller = make_controller(n, values)
    plant = {s.name: s.default for s in PLANT_PARAMETERS}
    plant.update(names["plant"].parameters)
    physics = CartPoleParams(**{k: plant[k] for k in PHYSICAL})
    state = (plant["x_0_m"], plant["v_0_m_s"], plant["theta_0_rad"], plant["omega_0_rad_s"])
    run = scenario.run
    h, t0 = run.step_size_s, run.start_time_s
    steps = round(run.horizon_s / h)
    signal = scenario.reference.signal if scenario.reference else None
    yd_of = (lambda t: [signal.derivative(t, i) for i in range(n + 1)]) if signal else (lambda t: [0.0] * (n + 1))
    rows = [(t0, state[2], state[3], state[0], state[1], 0.0, yd_of(t0)[0])]
    with frozen_heap():  # as the master's runs: the comparison is of the loops, not of the collector
        for k in range(steps):
            t = t0 + k * h
            tau = sum(d.signal.derivative(t, 0) for d in scenario.disturbances if d.target == "plant.tau_d")
            f_d = sum(d.signal.derivative(t, 0) for d in scenario.disturbances if d.target == "plant.F_d")
            u = controller.step([state[2], state[3]][:n], yd_of(t), h).u
            state = rk4_advance(t, state, (u, tau, f_d), physics, h, plant["max_internal_step_s"])
            t_next = t0 + (k + 1) * h
            rows.append((t_next, state[2], state[3], state[0], state[1], u, yd_of(t_next)[0]))
    return pd.DataFrame(rows, columns=["time", "plant.theta", "plant.omega", "plant.x_cart", "plant.v_cart",
                                       "controller.u", "reference.y_d"])
