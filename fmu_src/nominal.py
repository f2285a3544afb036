"""Nominal plant models f_n(x), g_n(x): what DROSMC cancels and where the ARBFNN prior g_0 comes from."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

NOMINAL_CONSTANT, NOMINAL_CARTPOLE = 0, 1  # the values of the parameter nominal_model


@dataclass(frozen=True)
class ConstantGainModel:
    """f_n = 0, g_n = g_0: for any plant whose model is unknown beyond the sign and size of its input gain."""

    g_0: float

    @property
    def g0_prior(self) -> float:
        return self.g_0

    def f(self, x: Sequence[float]) -> float:
        return 0.0

    def g(self, x: Sequence[float]) -> float:
        return self.g_0


@dataclass(frozen=True)
class CartPoleModel:
    """The cart-pole reduced to the pole angle (theta = 0 upright): theta'' = f(theta, theta') + g(theta) F.
    The defaults are the benchmark's nominal plant (docs/plant-and-scenarios.md); the FMU's nom_* parameters
    take their defaults from here."""

    cart_mass_kg: float = 1.0
    pole_mass_kg: float = 0.1
    half_length_m: float = 0.5
    gravity_m_s2: float = 9.8

    @property
    def g0_prior(self) -> float:
        return self.g((0.0, 0.0))

    def _effective_length(self, cos_t: float) -> float:
        m, total = self.pole_mass_kg, self.cart_mass_kg + self.pole_mass_kg
        return self.half_length_m * (4.0 / 3.0 - m * cos_t * cos_t / total)

    def f(self, x: Sequence[float]) -> float:
        theta, omega = x[0], x[1]
        s, c = math.sin(theta), math.cos(theta)
        m, total = self.pole_mass_kg, self.cart_mass_kg + self.pole_mass_kg
        return (self.gravity_m_s2 * s - m * self.half_length_m * omega * omega * s * c / total) / \
            self._effective_length(c)

    def g(self, x: Sequence[float]) -> float:
        c = math.cos(x[0])
        return c / (self.cart_mass_kg + self.pole_mass_kg) / self._effective_length(c)


def nominal_model_from_values(values: Mapping[str, float]) -> ConstantGainModel | CartPoleModel:
    """The nominal model a complete set of controller parameter values chooses."""
    if int(values["nominal_model"]) == NOMINAL_CARTPOLE:
        return CartPoleModel(values["nom_cart_mass_kg"], values["nom_pole_mass_kg"], values["nom_half_length_m"],
                             values["nom_gravity_m_s2"])
    return ConstantGainModel(values["g_0"])
