"""Levant's quasi-continuous sliding-mode controller (2005) of order n on sigma = e."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from ...fmu_common.parameters import ParameterProblem
from ...fmu_common.parameters import ParamSpec as P
from .base import Command, Controller, sign
from .registry import LAW_QC


class QuasiContinuousController(Controller):
    """With the nominal model cancelled: u = [y_d^(n) - f_n - qc_alpha Psi_{n-1}(e, ..., e^(n-1))] / g_n, where
    Psi_0 = sign(e); n = 2: Psi_1 = (e' + |e|^(1/2) sign e) / (|e'| + |e|^(1/2));
    n = 3: Psi_2 = [e'' + 2 (|e'| + |e|^(2/3))^(-1/2) (e' + |e|^(2/3) sign e)]
                   / [|e''| + 2 (|e'| + |e|^(2/3))^(1/2)]  (0/0 taken as 0). Continuous except at e = e' = 0."""

    law = LAW_QC
    starting_gains = {"qc_alpha": 150.0}  # this project's choice on T1, kept for every table

    @classmethod
    def own_parameters(cls, n: int) -> list[P]:
        return [P("qc_alpha", 50.0, "Quasi-continuous HOSM gain (law 5): u = [y_d^(n) - f_n - qc_alpha "
                  "Psi_{n-1}] / g_n", min=0.0)]

    @classmethod
    def problems(cls, get, n: int) -> list[ParameterProblem]:
        if n > 3:
            return [ParameterProblem("law", get("law"), f"the quasi-continuous law is written for n <= 3, this FMU "
                                                         f"has n = {n}")]
        return []

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        return {"qc_alpha": (1.0, 2000.0)}

    def _control(self, x, yd, e, s) -> Command:
        psi = quasi_continuous(e)
        f_n = self.model.f(x)
        g_n = self.bounded_gain(x)
        u_raw = (yd[self.n] - f_n - self.values["qc_alpha"] * psi) / g_n
        return Command(u_raw, psi, f_n, g_n)


def quasi_continuous(e: Sequence[float]) -> float:
    """Psi_{n-1}(e, ..., e^(n-1)) for n = 1, 2, 3."""
    if len(e) == 1:
        return sign(e[0])
    if len(e) == 2:
        r = math.sqrt(abs(e[0]))
        den = abs(e[1]) + r
        return (e[1] + math.copysign(r, e[0])) / den if den else 0.0
    m = abs(e[0]) ** (2.0 / 3.0)
    inner = abs(e[1]) + m
    if inner == 0.0:
        return sign(e[2])
    num = e[2] + 2.0 * (e[1] + math.copysign(m, e[0])) / math.sqrt(inner)
    den = abs(e[2]) + 2.0 * math.sqrt(inner)
    return num / den
