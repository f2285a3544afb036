"""Cart-pole physics with no FMI in it: the plant FMU and the in-process cross-check both call these.

Convention of the controllers' nominal model: theta = 0 upright, theta > 0 when the pole leans towards -x,
so a positive force on the cart gives a positive theta'' (g(theta) > 0 for |theta| < pi/2). Uniform rod of
half-length l on a cart, pivot damping b_p, viscous cart friction b_c (Florian's corrected Barto model).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .parameters import PARAMETERS

_DEFAULT = {spec.name: spec.default for spec in PARAMETERS}  # the one place the true plant's values are written

@dataclass(frozen=True)
class CartPoleParams:
    """Physical parameters; the defaults (from parameters.py) are the 'true plant' of
    docs/plant-and-scenarios.md (severe uncertainty)."""

    cart_mass_kg: float = _DEFAULT["cart_mass_kg"]
    pole_mass_kg: float = _DEFAULT["pole_mass_kg"]
    half_length_m: float = _DEFAULT["half_length_m"]
    gravity_m_s2: float = _DEFAULT["gravity_m_s2"]
    pivot_damping_N_m_s: float = _DEFAULT["pivot_damping_N_m_s"]
    cart_friction_N_s_m: float = _DEFAULT["cart_friction_N_s_m"]


def dynamics(t: float, state: Sequence[float], inputs: Sequence[float], p: CartPoleParams) -> tuple:
    """d/dt [x_cart, v_cart, theta, omega] for inputs (F, tau_d, F_d) held at their values."""
    _, v, theta, omega = state
    force, tau_d, f_d = inputs
    m, l = p.pole_mass_kg, p.half_length_m
    total = p.cart_mass_kg + m
    s, c = math.sin(theta), math.cos(theta)
    push = force + f_d - p.cart_friction_N_s_m * v - m * l * omega * omega * s
    length = l * (4.0 / 3.0 - m * c * c / total)
    alpha = (p.gravity_m_s2 * s + c * push / total - p.pivot_damping_N_m_s * omega / (m * l)
             + tau_d / (m * l)) / length
    accel = (force + f_d - p.cart_friction_N_s_m * v + m * l * (alpha * c - omega * omega * s)) / total
    return (v, accel, omega, alpha)


def rk4_advance(t: float, state: Sequence[float], inputs: Sequence[float], p: CartPoleParams, h: float,
                max_step: float) -> tuple:
    """The state after h: classical RK4 on equal substeps no longer than max_step, inputs held."""
    count = max(1, math.ceil(h / max_step - 1e-9))
    dt = h / count
    half, sixth = 0.5 * dt, dt / 6.0
    x, v, th, om = state
    for i in range(count):
        ti = t + i * dt
        a1, b1, c1, d1 = dynamics(ti, (x, v, th, om), inputs, p)
        a2, b2, c2, d2 = dynamics(ti + half, (x + half * a1, v + half * b1, th + half * c1, om + half * d1), inputs, p)
        a3, b3, c3, d3 = dynamics(ti + half, (x + half * a2, v + half * b2, th + half * c2, om + half * d2), inputs, p)
        a4, b4, c4, d4 = dynamics(ti + dt, (x + dt * a3, v + dt * b3, th + dt * c3, om + dt * d3), inputs, p)
        x += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        v += sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        th += sixth * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        om += sixth * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    return (x, v, th, om)


def energy(state: Sequence[float], p: CartPoleParams) -> float:
    """Total mechanical energy (J), zero for the cart at rest with the pole upright; conserved without
    damping, friction or input (a check of the integrator)."""
    _, v, theta, omega = state
    m, l = p.pole_mass_kg, p.half_length_m
    # pole centre of mass: x_p = x - l sin(theta) (theta > 0 leans towards -x), y_p = l cos(theta)
    vpx = v - l * omega * math.cos(theta)
    vpy = -l * omega * math.sin(theta)
    kinetic = 0.5 * p.cart_mass_kg * v * v + 0.5 * m * (vpx * vpx + vpy * vpy) + 0.5 * (m * l * l / 3.0) * omega ** 2
    return kinetic + m * p.gravity_m_s2 * l * (math.cos(theta) - 1.0)


def disturbance_torque_N_m(accel_rad_s2: float, p: CartPoleParams) -> float:
    """The pivot torque that gives an angular acceleration D at theta = 0: tau = D m l^2 (4/3 - m / (m_c + m))."""
    m, l = p.pole_mass_kg, p.half_length_m
    return accel_rad_s2 * m * l * l * (4.0 / 3.0 - m / (p.cart_mass_kg + m))
