"""Super-twisting (Levant 1993) on the sliding variable, with the nominal model cancelled."""
from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from ...fmu_common.parameters import ParamSpec as P
from .base import SURFACE_SPACE, Command, Controller, root, sign, twisting_space
from .registry import LAW_STA


class StaStates(NamedTuple):
    v_sta: float  # the integral part of the super-twisting


class StaController(Controller):
    """Super-twisting on the drive (s^(r-1), or zeta), with the nominal model cancelled:
    u = [N - f_n - (k_{r-1} s^(r-2)) - k_r |drive|^(1/2) sign(drive) - R - v] / g_n, v' = sta_beta sign(drive).
    v is integrated with the communication step (forward Euler, held while saturated)."""

    law = LAW_STA
    starting_gains = {"r": 1, "lambda_0": 5.0, "lambda_I": 0.0, "k_1": 15.0, "sta_beta": 300.0}  # tuned on T1

    @classmethod
    def own_parameters(cls, n: int) -> list[P]:
        return [P("sta_beta", 50.0, "Super-twisting integral gain (laws 4, 6): v' = -sta_beta sign(drive); k_r is "
                  "its root gain: -k_r sqrt(abs(drive)) sign(drive) + v", min=0.0)]

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        return {**SURFACE_SPACE, **twisting_space(r)}

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.sta_beta = v["sta_beta"]
        if not hasattr(self, "v_sta"):
            self.v_sta = 0.0

    def _cancelled(self, x, f_n: float) -> float:
        """The f the law cancels: the nominal model's f_n (ESO-STA adds its observer's estimate)."""
        return f_n

    def _control(self, x, yd, e, s) -> Command:
        drive, reaching = self._reaching(s, root)
        f_n, g_n = self.model.f(x), self.bounded_gain(x)
        f_est = self._cancelled(x, f_n)
        u_raw = (self.surface.shared_term(e, s, yd[self.n]) - f_est - reaching - self.v_sta) / g_n
        return Command(u_raw, drive, f_est, g_n, (x[0], f_n, g_n))  # the sample ESO-STA's observer steps on

    def _adapted(self, h, drive, u, pending, hold) -> StaStates:
        return StaStates(self.v_sta if hold else self.v_sta + h * self.sta_beta * sign(drive))

    def _adapted_check(self, adapted: StaStates) -> float:
        return adapted.v_sta

    def _commit(self, adapted: StaStates) -> None:
        self.v_sta = adapted.v_sta

    def _estimate(self) -> float:
        return self.v_sta

    def get_state(self) -> dict:
        return {**super().get_state(), "v_sta": self.v_sta}

    def set_state(self, state: Mapping) -> None:
        super().set_state(state)
        self.v_sta = float(state["v_sta"])
