"""Duffing oscillator with viscous and (smoothed) Coulomb friction, with no FMI in it.

    m x'' = F + F_d - c x' - k x - k3 x^3 - F_c tanh(x' / v_s)

A SISO plant of relative degree two that the controller's generic constant-gain model (f = 0, g = g_0)
knows nothing of: the spring, its hardening and the friction are all "uncertainty" for the controller.
"""
from __future__ import annotations

import math
from collections.abc import Mapping


def acceleration(x: float, v: float, force: float, p: Mapping[str, float]) -> float:
    """x'' for the force F + F_d held at `force`."""
    spring = p["stiffness_N_m"] * x + p["hardening_N_m3"] * x * x * x
    friction = p["damping_N_s_m"] * v + p["coulomb_N"] * math.tanh(v / p["stribeck_velocity_m_s"])
    return (force - spring - friction) / p["mass_kg"]


def rk4_advance(x: float, v: float, force: float, p: Mapping[str, float], h: float,
                max_step: float) -> tuple[float, float]:
    """(x, v) after h: classical RK4 on equal substeps no longer than max_step, the force held."""
    count = max(1, math.ceil(h / max_step - 1e-9))
    dt = h / count
    half, sixth = 0.5 * dt, dt / 6.0
    for _ in range(count):
        a1 = acceleration(x, v, force, p)
        a2 = acceleration(x + half * v, v + half * a1, force, p)
        v2 = v + half * a1
        a3 = acceleration(x + half * v2, v + half * a2, force, p)
        v3 = v + half * a2
        a4 = acceleration(x + dt * v3, v + dt * a3, force, p)
        v4 = v + dt * a3
        x += sixth * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return x, v
