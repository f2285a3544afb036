"""Super-twisting with an extended-state observer (Han; Gao) for the lumped disturbance."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from ...fmu_common.parameters import ParameterProblem, power_problems
from ...fmu_common.parameters import ParamSpec as P
from .base import ESO_BANDWIDTH_SPACE, SURFACE_SPACE, twisting_space
from .registry import LAW_ESO_STA
from .sta import StaController


class EsoStaStates(NamedTuple):
    v_sta: float
    z_eso: list  # observer states z_1..z_n ~ y..y^(n-1), z_{n+1} ~ d


class EsoStaController(StaController):
    """Super-twisting with an extended-state observer estimating what the nominal model misses,
    d = y^(n) - f_n(x) - g_n(x) u: observer error poles all at -eso_bandwidth, driven by the measured y only.
    u = [N - f_n(x) - z_{n+1} - reaching - v] / g_n(x), g_n kept within [g_min, g_max].

    Why the nominal model: an observer that must also estimate the part of y^(n) the model knows (the
    pendulum's gravity term) spends its bandwidth on it, and a lower bandwidth then leaves a larger error
    (the weaker baseline issue #28 found). With nominal_model = 0 (f_n = 0, g_n = g_0) it is the model-free
    ADRC form, d = y^(n) - g_0 u."""

    law = LAW_ESO_STA
    starting_gains = {"r": 1, "lambda_0": 5.0, "lambda_I": 0.0, "k_1": 5.0, "sta_beta": 20.0,
                      "eso_bandwidth": 100.0}  # this project's choice on T1, kept for every table

    @classmethod
    def own_parameters(cls, n: int) -> list[P]:
        return [P("eso_bandwidth", 50.0, "Extended-state observer bandwidth omega_0 (law 6): poles of the observer "
                  "error at -omega_0", unit="1/s", min=0.0, min_exclusive=True)]

    @classmethod
    def problems(cls, get, n: int) -> list[ParameterProblem]:
        return power_problems(get, [("eso_bandwidth", n + 1)])

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        """The surface e' + lambda_0 e without an integral (the observer and v already hold a constant
        disturbance; an integral sliding surface only slows the loop), the super-twisting gains, the bandwidth.
        For n > 2 the other lambda_i keep their values (`hosmc tune --params` searches them); a scenario that
        sets surface_pole (which overrides lambda_i) has the surface searched by its pole."""
        surface = SURFACE_SPACE if values.get("surface_pole", 0.0) > 0 else {"lambda_0": (0.4, 40.0)}
        return {**surface, **twisting_space(r), "eso_bandwidth": ESO_BANDWIDTH_SPACE}

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        w = v["eso_bandwidth"]
        self.eso_gains = [math.comb(self.n + 1, i) * w ** i for i in range(1, self.n + 2)]
        if not hasattr(self, "z_eso"):
            self.z_eso = [0.0] * (self.n + 1)
            self._eso_started = False

    def _cancelled(self, x, f_n: float) -> float:
        if not self._eso_started:  # start the observer on the first measurement, d = 0
            self.z_eso = list(x[: self.n]) + [0.0]
            self._eso_started = True
        return f_n + self.z_eso[self.n]

    def _adapted(self, h, drive, u, pending, hold) -> EsoStaStates:
        v_sta = super()._adapted(h, drive, u, pending, hold).v_sta
        y, f_n, g_n = pending  # the sample's measured y and nominal model (StaController._control)
        z, n = self.z_eso, self.n
        innovation = y - z[0]
        new = [z[i] + h * (z[i + 1] + self.eso_gains[i] * innovation) for i in range(n)]
        new[n - 1] += h * (f_n + g_n * u)
        new.append(z[n] + h * self.eso_gains[n] * innovation)
        return EsoStaStates(v_sta, new)

    def _adapted_check(self, adapted: EsoStaStates) -> float:
        return adapted.v_sta + sum(adapted.z_eso)

    def _commit(self, adapted: EsoStaStates) -> None:
        self.v_sta, self.z_eso = adapted

    def get_state(self) -> dict:
        return {**super().get_state(), "z_eso": list(self.z_eso), "eso_started": self._eso_started}

    def set_state(self, state: Mapping) -> None:
        super().set_state(state)
        self.z_eso, self._eso_started = [float(v) for v in state["z_eso"]], bool(state["eso_started"])
