"""Fixed-step co-simulation algorithms: the only place where the stepping order lives.

Both step slave i at base step k only when k is a multiple of its decimation d_i, over d_i h.
- GaussSeidel(order): slaves step one after the other, each fed with the outputs its predecessors in this
  step have just produced (controller first: the plant sees u(t_k) over [t_k, t_k + h], no delay).
- Jacobi: every slave is fed with the outputs at t_k, then all step (one communication step of delay on
  every connection).
The Execution calls `start` once per run, then `step` at every base step.
"""
from __future__ import annotations

from typing import Sequence


class GaussSeidel:
    name = "gauss-seidel"

    def __init__(self, order: Sequence[str] | None = None):
        self.order = list(order) if order else None
        self._plan: list[tuple[int, int]] = []

    def start(self, execution) -> None:
        """Called once per run, before the first step: the order and decimations, resolved."""
        self._plan = [(index, execution.decimation[index]) for index in execution.step_order(self.order)]

    def step(self, execution, k: int, t: float) -> None:
        for index, every in self._plan:
            if every == 1 or k % every == 0:
                execution.transfer(index)
                execution.advance(index, t)
                execution.refresh(index)


class Jacobi:
    name = "jacobi"

    def __init__(self):
        self._every: list[tuple[int, int]] = []

    def start(self, execution) -> None:
        self._every = list(enumerate(execution.decimation))

    def step(self, execution, k: int, t: float) -> None:
        due = [index for index, every in self._every if every == 1 or k % every == 0]
        for index in due:  # all inputs from the outputs at t_k, before anyone steps
            execution.transfer(index)
        for index in due:
            execution.advance(index, t)
        for index in due:
            execution.refresh(index)


ALGORITHMS = {"gauss-seidel": GaussSeidel, "jacobi": Jacobi}
