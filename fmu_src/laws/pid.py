"""PID, the paper's linear baseline."""
from __future__ import annotations

from .base import Command, Controller
from .registry import LAW_PID


class PidController(Controller):
    """PID on the same error: u = -(kp e + ki I + kd e'), e = y - y_d (stabilising for g > 0)."""

    law = LAW_PID

    def _control(self, x, yd, e, s) -> Command:
        v = self.values
        de = e[1] if self.n > 1 else 0.0
        u_raw = -(v["kp"] * e[0] + v["ki"] * self.surface.integral + v["kd"] * de)
        return Command(u_raw, s[self.r - 1], 0.0, 0.0)
