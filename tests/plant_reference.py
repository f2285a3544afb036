"""An independent reference for the plant FMU: scipy's solve_ivp at tight tolerance on the same dynamics,
with inputs piecewise constant on 0.5 s segments (so that every communication grid that lands on the
segment ends sees exactly the same inputs). `python -m tests.plant_reference` rewrites
plant_fmu/reference_result.csv, the regression reference the tests compare the FMU against."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hosmc.plant_fmu.dynamics import CartPoleParams, dynamics

SEGMENT_S = 0.5
HORIZON_S = 10.0
INITIAL = (0.0, 0.0, 0.3, 0.0)  # x, v, theta, omega: the pole starts 0.3 rad from upright and falls


def inputs_at(t: float) -> tuple[float, float, float]:
    """F, tau_d, F_d on the segment that contains t (segments [0.5 i, 0.5 (i + 1)))."""
    i = math.floor((t + 1e-9) / SEGMENT_S)
    force = 3.0 * math.sin(1.3 * i)
    tau_d = 0.05 if i >= 4 else 0.0
    f_d = -0.5 if i % 3 == 0 else 0.0
    return force, tau_d, f_d


def reference(times: np.ndarray, params: CartPoleParams = CartPoleParams(), rtol: float = 1e-12) -> np.ndarray:
    """State [x, v, theta, omega] at each of `times` (sorted, from 0)."""
    from scipy.integrate import solve_ivp

    out = np.empty((len(times), 4))
    state = np.array(INITIAL, dtype=float)
    segments = round(HORIZON_S / SEGMENT_S)
    for i in range(segments):
        t0, t1 = i * SEGMENT_S, (i + 1) * SEGMENT_S
        u = inputs_at(t0)
        mask = (times >= t0 - 1e-12) & ((times < t1 - 1e-12) | ((i == segments - 1) & (times <= t1 + 1e-12)))
        sol = solve_ivp(lambda t, y: dynamics(t, y, u, params), (t0, t1), state, method="DOP853", rtol=rtol,
                        atol=1e-14, dense_output=True)
        if mask.any():
            out[mask] = sol.sol(times[mask]).T
        state = sol.y[:, -1]
    return out


def main() -> None:
    times = np.round(np.arange(0, 1001) * 0.01, 10)
    states = reference(times)
    path = Path(__file__).resolve().parent.parent / "plant_fmu" / "reference_result.csv"
    lines = ["time,x_cart,v_cart,theta,omega"]
    lines += [f"{t:.2f}," + ",".join(f"{v:.15e}" for v in row) for t, row in zip(times, states)]
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
