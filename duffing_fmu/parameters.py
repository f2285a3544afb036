"""The Duffing plant's parameters: one table that drives the FMU interface, its model description and validation."""
from __future__ import annotations

from ..fmu_common.parameters import ParamSpec

_P = ParamSpec
PARAMETERS = [
    _P("mass_kg", 1.0, "Moving mass m", unit="kg", min=0.0, min_exclusive=True),
    _P("damping_N_s_m", 0.4, "Viscous damping c", unit="N.s/m", min=0.0),
    _P("stiffness_N_m", 2.0, "Linear spring stiffness k", unit="N/m"),
    _P("hardening_N_m3", 10.0, "Cubic spring coefficient k3 (> 0 hardening, < 0 softening)", unit="N/m3"),
    _P("coulomb_N", 0.5, "Coulomb friction force F_c (smoothed: F_c tanh(v / v_s))", unit="N", min=0.0),
    _P("stribeck_velocity_m_s", 0.01, "Velocity v_s of the friction's tanh smoothing", unit="m/s", min=0.0,
       min_exclusive=True),
    _P("x_0_m", 0.2, "Initial position", unit="m", tunable=False),
    _P("v_0_m_s", 0.0, "Initial velocity", unit="m/s", tunable=False),
    _P("max_internal_step_s", 0.0005, "Longest RK4 substep inside a communication step", unit="s", min=0.0,
       min_exclusive=True),
    _P("position_limit_m", 5.0, "Position magnitude beyond which the output 'fallen' is true (the plant left its "
       "operating range)", unit="m", min=0.0, min_exclusive=True),
]
PHYSICAL = ("mass_kg", "damping_N_s_m", "stiffness_N_m", "hardening_N_m3", "coulomb_N", "stribeck_velocity_m_s")

