"""Super-twisting with an extended-state observer (Han; Gao) for the lumped disturbance."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from ...fmu_common.parameters import ParameterProblem, power_problems
from ...fmu_common.parameters import ParamSpec as P
from .registry import LAW_ESO_STA
from .sta import StaController


class EsoStaStates(NamedTuple):
    v_sta: float
    z_eso: list  # observer states z_1..z_n ~ y..y^(n-1), z_{n+1} ~ d


class EsoStaController(StaController):
    """Super-twisting with an extended-state observer estimating the lumped disturbance d = y^(n) - b0 u:
    observer error poles all at -eso_bandwidth, driven by the measured y only, b0 = the nominal g_n(0).
    u = [N - z_{n+1} - reaching - v] / b0."""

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
        return {**super().search_space(r, values), "eso_bandwidth": (5.0, 1000.0)}

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        w = v["eso_bandwidth"]
        self.eso_gains = [math.comb(self.n + 1, i) * w ** i for i in range(1, self.n + 2)]
        self.b0 = self.model.g0_prior
        if not hasattr(self, "z_eso"):
            self.z_eso = [0.0] * (self.n + 1)
            self._eso_started = False

    def _lumped_estimate(self, x) -> float:
        if not self._eso_started:  # start the observer on the first measurement, d = 0
            self.z_eso = list(x[: self.n]) + [0.0]
            self._eso_started = True
        return self.z_eso[self.n]

    def _gain(self, x) -> float:
        return self.b0

    def _adapted(self, h, drive, u, pending, hold) -> EsoStaStates:
        v_sta = super()._adapted(h, drive, u, pending, hold).v_sta
        z, n = self.z_eso, self.n
        innovation = self._y - z[0]
        new = [z[i] + h * (z[i + 1] + self.eso_gains[i] * innovation) for i in range(n)]
        new[n - 1] += h * self.b0 * u
        new.append(z[n] + h * self.eso_gains[n] * innovation)
        return EsoStaStates(v_sta, new)

    def step(self, x, yd, h):
        self._y = x[0] if math.isfinite(x[0]) else 0.0  # the observer's measurement (a NaN is refused later)
        return super().step(x, yd, h)

    def _adapted_check(self, adapted: EsoStaStates) -> float:
        return adapted.v_sta + sum(adapted.z_eso)

    def _commit(self, adapted: EsoStaStates) -> None:
        self.v_sta, self.z_eso = adapted

    def get_state(self) -> dict:
        return {**super().get_state(), "z_eso": list(self.z_eso), "eso_started": self._eso_started}

    def set_state(self, state: Mapping) -> None:
        super().set_state(state)
        self.z_eso, self._eso_started = [float(v) for v in state["z_eso"]], bool(state["eso_started"])
