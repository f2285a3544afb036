"""Super-twisting (Levant 1993) on the sliding variable, with the nominal model cancelled."""
from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from .base import Command, Controller, root, sign
from .registry import LAW_STA


class StaStates(NamedTuple):
    v_sta: float  # the integral part of the super-twisting


class StaController(Controller):
    """Super-twisting on the drive (s^(r-1), or zeta), with the nominal model cancelled:
    u = [N - f_n - (k_{r-1} s^(r-2)) - k_r |drive|^(1/2) sign(drive) - R - v] / g_n, v' = sta_beta sign(drive).
    v is integrated with the communication step (forward Euler, held while saturated)."""

    law = LAW_STA

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.sta_beta = v["sta_beta"]
        if not hasattr(self, "v_sta"):
            self.v_sta = 0.0

    def _lumped_estimate(self, x) -> float:
        """The f the law cancels: the nominal model's (the observer's estimate in ESO-STA)."""
        return self.model.f(x)

    def _gain(self, x) -> float:
        return self.bounded_gain(x)

    def _control(self, x, yd, e, s) -> Command:
        drive, reaching = self._reaching(s, root)
        f_est, g_est = self._lumped_estimate(x), self._gain(x)
        u_raw = (self.surface.shared_term(e, s, yd[self.n]) - f_est - reaching - self.v_sta) / g_est
        return Command(u_raw, drive, f_est, g_est)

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
