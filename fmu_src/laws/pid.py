"""PID, the paper's linear baseline."""
from __future__ import annotations

from collections.abc import Mapping

from ...fmu_common.parameters import ParamSpec as P
from .base import Command, Controller
from .registry import LAW_PID


class PidController(Controller):
    """PID on the same error: u = -(kp e + ki I + kd e'), e = y - y_d (stabilising for g > 0)."""

    law = LAW_PID

    @classmethod
    def own_parameters(cls, n: int) -> list[P]:
        return [P("kp", 100.0, "PID proportional gain: u = -(kp e + ki I + kd e')", min=0.0),
                P("ki", 10.0, "PID integral gain", min=0.0),
                P("kd", 100.0, "PID derivative gain (uses the measured e' = x[2] - yd[2]; ignored when n = 1)",
                  min=0.0)]

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        return {"kp": (0.1, 5000.0), "ki": (0.01, 2000.0), "kd": (0.1, 2000.0)}

    def _control(self, x, yd, e, s) -> Command:
        v = self.values
        de = e[1] if self.n > 1 else 0.0
        u_raw = -(v["kp"] * e[0] + v["ki"] * self.surface.integral + v["kd"] * de)
        return Command(u_raw, s[self.r - 1], 0.0, 0.0)
