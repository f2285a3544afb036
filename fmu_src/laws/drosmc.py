"""DROSMC, the paper's discontinuous r-th order sliding-mode baseline (eq. 18)."""
from __future__ import annotations

from .base import Command, Controller, sign
from .registry import LAW_DROSMC


class DrosmcController(Controller):
    """DROSMC (eq. 18): u = [N - f_n - k_{r-1} s^(r-2) - k_r sign(s^(r-1)) - R] / g_n, g_n kept in bounds."""

    law = LAW_DROSMC

    def _control(self, x, yd, e, s) -> Command:
        f_n = self.model.f(x)
        g_n = self.bounded_gain(x)
        drive, reaching = self._reaching(s, sign)
        u_raw = (self.surface.shared_term(e, s, yd[self.n]) - f_n - reaching) / g_n
        return Command(u_raw, drive, f_n, g_n)
