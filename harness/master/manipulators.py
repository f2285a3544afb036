"""Manipulators: asked at `step_commencing` to drive inputs (disturbances, references, noise, parameter changes).

They never touch an FMU directly: they tell the Execution what an input should be (`set_input`, `add_input`)
or ask it to change a parameter, and the Algorithm hands the values to the FMUs in one call per instance.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np


class Manipulator(Protocol):
    """What the Execution asks of a manipulator: the inputs it drives (`targets`, wired once), a fresh start
    at each run (`simulation_initialized`), and its action at every step (`step_commencing`)."""

    targets: Sequence[str]

    def simulation_initialized(self, execution, t: float) -> None: ...

    def step_commencing(self, execution, t: float) -> None: ...


class _Stateless:
    """The manipulators without per-run state start each run as they are."""

    targets: Sequence[str] = ()

    def simulation_initialized(self, execution, t: float) -> None:
        pass


class InputSignal(_Stateless):
    """Adds a signal to an input (on a connected input: on top of the connected value)."""

    def __init__(self, target: str, signal):
        self.target, self.signal = target, signal
        self.targets = [target]

    def step_commencing(self, execution, t: float) -> None:
        execution.add_input(self.target, self.signal.derivative(t, 0))


class SensorNoise:
    """Seeded Gaussian noise added to a connected input; the same seed gives the same sequence."""

    def __init__(self, target: str, std: float, seed: int):
        self.target, self.std, self.seed = target, std, seed
        self.targets = [target]
        self.rng = np.random.default_rng(seed)

    def simulation_initialized(self, execution, t: float) -> None:
        self.rng = np.random.default_rng(self.seed)  # every run draws the same sequence

    def step_commencing(self, execution, t: float) -> None:
        execution.add_input(self.target, float(self.rng.normal(0.0, self.std)))


class ParameterChange:
    """Sets a (tunable) parameter once, at the first step whose time reaches time_s."""

    targets: Sequence[str] = ()  # drives no input

    def __init__(self, target: str, time_s: float, value: float):
        self.target, self.time_s, self.value = target, time_s, value
        self.done = False

    def simulation_initialized(self, execution, t: float) -> None:
        self.done = False

    def step_commencing(self, execution, t: float) -> None:
        if not self.done and t + 1e-9 >= self.time_s:
            execution.set_parameter(self.target, self.value)
            self.done = True


class ReferenceGenerator:
    """Supplies y_d and its derivatives to `<instance>.yd[1]`..`yd[count]` (count = n + 1)."""

    def __init__(self, instance: str, signal, count: int, prefix: str = "yd"):
        self.instance, self.signal, self.count = instance, signal, count
        self.targets: Sequence[str] = [f"{instance}.{prefix}[{i + 1}]" for i in range(count)]
        self._done = False  # a time-invariant signal, set this run

    def value(self, t: float) -> float:
        return self.signal.derivative(t, 0)

    def step_commencing(self, execution, t: float) -> None:
        if self._done:  # a time-invariant reference, already set (inputs hold their values)
            return
        for order, target in enumerate(self.targets):
            execution.set_input(target, self.signal.derivative(t, order))
        self._done = getattr(self.signal, "time_invariant", False)

    def simulation_initialized(self, execution, t: float) -> None:
        self._done = False
