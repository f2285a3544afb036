"""Fixed-step co-simulation algorithms: the only place where the stepping order lives.

Both step slave i at base step k only when k is a multiple of its decimation d_i, over d_i h.
- GaussSeidel(order): slaves step one after the other, each fed with the outputs its predecessors in this
  step have just produced (controller first: the plant sees u(t_k) over [t_k, t_k + h], no delay).
- Jacobi: every slave is fed with the outputs at t_k, then all step (one communication step of delay on
  every connection).
The Execution calls `start(execution)` once per run (the algorithm takes the members it steps, in its
order), then `step(k, t)` at every base step; each member due is handed its inputs (`transfer`), stepped
(`advance`) and read (`refresh`), as libcosim's fixed-step algorithm does with its simulators.
"""
from __future__ import annotations

from collections.abc import Sequence


class GaussSeidel:
    name = "gauss-seidel"

    def __init__(self, order: Sequence[str] | None = None):
        self.order = list(order) if order else None
        self._plan: list = []

    def start(self, execution) -> None:
        """Called once per run, before the first step: the members in stepping order."""
        self._plan = execution.ordered(self.order)

    def step(self, k: int, t: float) -> None:
        for member in self._plan:
            if member.decimation == 1 or k % member.decimation == 0:
                member.transfer()
                member.advance(t)
                member.refresh()


class Jacobi:
    name = "jacobi"

    def __init__(self, order: Sequence[str] | None = None):  # every member is fed before any steps: no order
        self._members: list = []

    def start(self, execution) -> None:
        self._members = execution.ordered(None)

    def step(self, k: int, t: float) -> None:
        due = [m for m in self._members if m.decimation == 1 or k % m.decimation == 0]
        for member in due:  # all inputs from the outputs at t_k, before anyone steps
            member.transfer()
        for member in due:
            member.advance(t)
        for member in due:
            member.refresh()


ALGORITHMS = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}
