"""The plant's parameters: one table that drives the FMU interface, its model description and validation."""
from __future__ import annotations

import math
from collections.abc import Mapping

from ..fmu_common.parameters import ParamSpec, check_values

_P = ParamSpec
PARAMETERS = [
    _P("cart_mass_kg", 1.3, "Cart mass m_c (true plant: nominal 1 kg + 30 %)", unit="kg", min=0.0, min_exclusive=True),
    _P("pole_mass_kg", 0.25, "Pole mass m (true plant: nominal 0.1 kg + 150 %)", unit="kg", min=0.0,
       min_exclusive=True),
    _P("half_length_m", 0.6, "Pole half-length l (true plant: nominal 0.5 m + 20 %)", unit="m", min=0.0,
       min_exclusive=True),
    _P("gravity_m_s2", 9.8, "Gravitational acceleration g0", unit="m/s2", min=0.0),
    _P("pivot_damping_N_m_s", 0.02, "Pivot damping b_p (unmodelled by the nominal model)", unit="N.m.s/rad", min=0.0),
    _P("cart_friction_N_s_m", 0.0, "Viscous cart friction b_c", unit="N.s/m", min=0.0),
    _P("theta_0_rad", 0.1, "Initial pole angle (0 = upright)", unit="rad", tunable=False),
    _P("omega_0_rad_s", 0.0, "Initial pole angular rate", unit="rad/s", tunable=False),
    _P("x_0_m", 0.0, "Initial cart position", unit="m", tunable=False),
    _P("v_0_m_s", 0.0, "Initial cart velocity", unit="m/s", tunable=False),
    _P("max_internal_step_s", 0.001, "Longest RK4 substep inside a communication step", unit="s", min=0.0,
       min_exclusive=True),
    _P("fall_limit_rad", math.pi / 2, "Angle magnitude beyond which the output 'fallen' is true", unit="rad", min=0.0,
       min_exclusive=True),
]
PHYSICAL = ("cart_mass_kg", "pole_mass_kg", "half_length_m", "gravity_m_s2", "pivot_damping_N_m_s",
            "cart_friction_N_s_m")


def default_values() -> dict[str, float]:
    return {s.name: s.default for s in PARAMETERS}


def check_parameters(values: Mapping[str, float]) -> list[str]:
    """Why each invalid parameter is refused (empty when all are usable)."""
    return [str(problem) for problem in check_values(PARAMETERS, values)]
