"""ESO-STA against a textbook peer, opensmc's ESO + super-twisting, on T1 with the same tuning protocol (#28).

    pip install opensmc          # the peer: for this script only, never a dependency of hosmc
    python -m benchmarks.bench_opensmc --seeds 5 --trials 40 --hosmc-study DIR

The peer is opensmc 2.0's own parts (`ExtendedStateObserver`, third order, its default gains 6, 11, 6 over
epsilon; `SuperTwisting`) on the textbook surface s = e' + c e, around the nominal cart-pole model:
u = [-f_n(x) - c e' - sigma_hat + u_r(s)] / g_n(x), the observer fed the virtual input f_n(x) + g_n(x) u so that
sigma_hat is what the model misses. It runs in-process on the plant FMU's own physics
(plant_fmu/dynamics.py, RK4 with the FMU's default substep), the controller sampled at 1 ms with u held,
T1's initial angle and step disturbance, and the sensor noise of `hosmc compare` (theta std L, omega 10 L).

The protocol is `hosmc tune`'s (tune._study: optuna's seeded, multivariate, constrained TPE, asked in batches of
8 after trial 0, the peer's defaults as trial 0), the objective IAE, the constraint TV(u)/s within the budget
`hosmc compare` uses (the paper's ARBFNN gains' at that noise level), a fall or a non-finite u infeasible.
The peer's space: c [0.4, 40] (2 x the surface-pole range), k1 [0.1, 500], k2 [0.1, 5000], 1/epsilon [5, 250].

Before it tunes, the script checks its loop is the benchmark's plant: hosmc's own ESO-STA law (the Python
class the FMU wraps) run in this loop at its starting gains gives the IAE `hosmc run` gives with the FMUs.
With --hosmc-study (a `hosmc compare --laws ESO-STA` folder), it prints hosmc's ESO-STA rows beside the peer's.
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

H_S, HORIZON_S, THETA_0_RAD = 1e-3, 10.0, 0.1
STEP_TIME_S, STEP_TORQUE_N_M = 2.5, 5.274193548  # T1: D = 50 rad/s^2 as the true plant's pivot torque
PEER_SPACE = {"c": (0.4, 40.0), "k1": (0.1, 500.0), "k2": (0.1, 5000.0), "bandwidth": (5.0, 250.0)}
PEER_START = {"c": 5.0, "k1": 15.0, "k2": 10.0, "bandwidth": 100.0}  # opensmc's defaults (epsilon 0.01)


def closed_loop(control, level: float) -> dict:
    """T1 in-process: `control(x_measured, t) -> u` sampled every H_S, u held over the step; IAE, TV(u)/s."""
    from hosmc.plant_fmu.dynamics import CartPoleParams, rk4_advance
    from hosmc.plant_fmu.parameters import PARAMETERS
    from hosmc.studies.metrics import compute_metrics

    plant = CartPoleParams()
    limit = next(p.default for p in PARAMETERS if p.name == "fall_limit_rad")
    substep = next(p.default for p in PARAMETERS if p.name == "max_internal_step_s")
    noise = [np.random.default_rng(1), np.random.default_rng(2)]
    state, steps = (0.0, 0.0, THETA_0_RAD, 0.0), round(HORIZON_S / H_S)
    times, thetas, us = np.arange(steps + 1) * H_S, np.empty(steps + 1), np.empty(steps + 1)
    for k in range(steps + 1):
        t = k * H_S
        measured = [state[2] + level * noise[0].standard_normal(), state[3] + 10 * level * noise[1].standard_normal()]
        u = control(measured, t)
        thetas[k], us[k] = state[2], u
        if not math.isfinite(u) or abs(state[2]) > limit:
            return {"IAE": math.nan, "tv_u_per_s": math.nan, "fell": abs(state[2]) > limit}
        if k < steps:
            state = rk4_advance(t, state, (u, STEP_TORQUE_N_M if t >= STEP_TIME_S else 0.0, 0.0), plant, H_S, substep)
    m = compute_metrics(pd.DataFrame({"time": times, "theta": thetas, "u": us}), "theta", "u")
    return {"IAE": m["IAE"], "tv_u_per_s": m["tv_u_per_s"], "fell": False}


def peer(gains: dict):
    """opensmc's ESO + super-twisting around the nominal model, as a `control(x, t)` of closed_loop."""
    from opensmc.estimators.eso import ExtendedStateObserver
    from opensmc.reaching.super_twisting import SuperTwisting

    from hosmc.fmu_src.nominal import CartPoleModel
    from hosmc.fmu_src.parameters import default_values

    model, defaults = CartPoleModel(), default_values(2)
    g_min, g_max = defaults["g_min"], defaults["g_max"]  # T1 keeps the FMU's defaults, as hosmc's ESO-STA does
    eso = ExtendedStateObserver(epsilon=1.0 / gains["bandwidth"], b_input=1.0, dt=H_S)
    sta = SuperTwisting(k1=gains["k1"], k2=gains["k2"], dt=H_S)
    c, started = gains["c"], [False]

    def control(x, t):
        if not started[0]:  # the observer starts on the first measurement, as hosmc's does
            eso._z[:] = [x[0], x[1], 0.0]
            started[0] = True
        sigma_hat = float(eso.state_estimates[2])
        s = x[1] + c * x[0]
        f_n, g_n = model.f(x), min(g_max, max(g_min, model.g(x)))
        u = (-f_n - c * x[1] - sigma_hat + sta.compute(s)) / g_n
        eso.estimate(t, x, f_n + g_n * u, y=x[0])  # the observer's virtual input: y'' = f_n + g_n u + sigma
        return u

    return control


def hosmc_eso_sta(values: dict):
    """hosmc's own ESO-STA law (the class its FMUs wrap) as a `control(x, t)` of closed_loop."""
    from hosmc.fmu_src.laws import make_controller

    law = make_controller(2, {"law": "ESO-STA", "nominal_model": 1, **values})
    return lambda x, t: law.step(x, [0.0, 0.0, 0.0], H_S).u


def tune_peer(seed: int, trials: int, level: float, budget: float) -> pd.DataFrame:
    """`hosmc tune`'s protocol on the peer (tune._study, batches of 8 after trial 0, infeasible told as such)."""
    import optuna

    from hosmc.studies.tune import INFEASIBLE, _study

    study = _study(seed, trials)
    space = {k: optuna.distributions.FloatDistribution(lo, hi, log=True) for k, (lo, hi) in PEER_SPACE.items()}
    study.enqueue_trial(dict(PEER_START))
    rows, number = [], 0
    while number < trials:
        asked = [study.ask(space) for _ in range(1 if number == 0 else min(8, trials - number))]
        for trial in asked:
            r = closed_loop(peer(trial.params), level)
            ok = math.isfinite(r["IAE"])
            trial.set_constraint("tv_u_per_s", r["tv_u_per_s"] - budget if ok else INFEASIBLE)
            study.tell(trial, r["IAE"] if ok else INFEASIBLE)
            rows.append({"trial": number, **trial.params, **r,
                         "status": "fell" if r["fell"] else ("failed" if not ok else
                                                             "ok" if r["tv_u_per_s"] <= budget else "over_budget")})
            number += 1
    return pd.DataFrame(rows)


def _search(args) -> dict:
    seed, trials, level, budget = args
    start = time.perf_counter()
    table = tune_peer(seed, trials, level, budget)
    ok = table[table["status"] == "ok"]
    best = ok.loc[ok["IAE"].idxmin()] if len(ok) else None
    return {"noise_std_rad": level, "seed": seed, "IAE": best["IAE"] if best is not None else math.nan,
            "tv_u_per_s": best["tv_u_per_s"] if best is not None else math.nan, "within_budget": len(ok),
            "gains": "-" if best is None else ", ".join(f"{k}={best[k]:.4g}" for k in PEER_SPACE),
            "wall_s": time.perf_counter() - start}


def budgets(fmu_dir: Path, levels, folder: Path) -> dict[float, float]:
    """The TV(u)/s budget of `hosmc compare` at each level (the paper's ARBFNN gains on T1)."""
    from hosmc.studies.matched import PAPER_LAW, _metrics_of, scenario_file

    return {level: _metrics_of(scenario_file(PAPER_LAW, level, folder), fmu_dir)["tv_u_per_s"] for level in levels}


def loop_check(fmu_dir: Path, folder: Path) -> tuple[float, float]:
    """hosmc's ESO-STA at its starting gains: IAE in this loop and with the FMUs (`hosmc run`)."""
    from hosmc.fmu_src.laws.eso_sta import EsoStaController
    from hosmc.studies.matched import _metrics_of, scenario_file

    here = closed_loop(hosmc_eso_sta(EsoStaController.starting_gains), 0.0)["IAE"]
    return here, _metrics_of(scenario_file("ESO-STA", 0.0, folder), fmu_dir)["IAE"]


def main() -> None:
    from hosmc.api import default_fmu_dir
    from hosmc.studies.statistics import ratio_of, spread

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--levels", default="0,0.001", help="sensor noise std of theta, rad (comma-separated)")
    parser.add_argument("--hosmc-study", type=Path, help="a `hosmc compare` folder with ESO-STA's matched_seeds.csv")
    args = parser.parse_args()
    levels = [float(v) for v in args.levels.split(",")]
    fmu_dir = default_fmu_dir()
    with tempfile.TemporaryDirectory(prefix="hosmc_peer_") as scenarios:  # the scenario files of both checks
        here, fmus = loop_check(fmu_dir, Path(scenarios))
        limits = budgets(fmu_dir, levels, Path(scenarios))
    print(f"loop check, hosmc ESO-STA at its starting gains: IAE {here:.6g} in this loop, {fmus:.6g} with the FMUs "
          f"(relative difference {abs(here - fmus) / fmus:.1e})")
    start = time.perf_counter()
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(_search, [(s, args.trials, level, limits[level]) for level in levels
                                       for s in range(args.seeds)]))
    frame = pd.DataFrame(rows)
    wall = time.perf_counter() - start
    print(f"opensmc ESO + super-twisting, {args.seeds} seeds x {args.trials} trials ({wall:.0f} s)")
    ours = pd.read_csv(args.hosmc_study / "matched_seeds.csv") if args.hosmc_study else None
    for level in levels:
        peer_iae = frame[frame["noise_std_rad"] == level]["IAE"].tolist()
        s = spread(peer_iae)
        print(f"noise {level:g} (budget TV(u)/s {limits[level]:.4g}): peer IAE median {s.median:.4g} "
              f"[{s.ci_low:.4g}, {s.ci_high:.4g}], range {s.low:.4g}-{s.high:.4g}; by seed "
              + ", ".join(f"{v:.4g}" for v in peer_iae))
        if ours is not None:
            mine = ours[(ours["law"] == "ESO-STA") & (ours["noise_std_rad"] == level)]
            if "task" in mine:
                mine = mine[mine["task"] == "T1"]
            m = spread(mine["IAE"].tolist())
            r = ratio_of(mine["IAE"].tolist(), peer_iae)
            print(f"  hosmc ESO-STA IAE median {m.median:.4g} [{m.ci_low:.4g}, {m.ci_high:.4g}], range "
                  f"{m.low:.4g}-{m.high:.4g}; hosmc / peer = {r.ratio:.3g} [{r.ci_low:.3g}, {r.ci_high:.3g}]: "
                  f"{r.verdict('hosmc ESO-STA', 'the peer')}")
    for r in frame.itertuples():
        print(f"  noise {r.noise_std_rad:g} seed {r.seed}: IAE {r.IAE:.4g} TV {r.tv_u_per_s:.4g} ({r.gains}; "
              f"{r.within_budget}/{args.trials} within the budget, {r.wall_s:.0f} s)")


if __name__ == "__main__":
    main()
