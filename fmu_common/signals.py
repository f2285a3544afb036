"""Time signals for disturbances and references: value and derivatives at a time, pure functions of t.

A step switches at t >= time_s (compared with a tolerance of 1e-9 s so that t = k h lands on the intended
side), derivatives of steps are taken as zero, piecewise-linear tables hold their end values. A signal
whose `time_invariant` is true has the same value and derivatives at every t (manipulators apply it once).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np  # the table signal; the FMUs ship numpy anyway

_TOL_S = 1e-9


@dataclass(frozen=True)
class Constant:
    value: float = 0.0
    time_invariant = True

    def derivative(self, t: float, order: int) -> float:
        return self.value if order == 0 else 0.0


@dataclass(frozen=True)
class Step:
    time_s: float
    amplitude: float
    initial: float = 0.0

    def derivative(self, t: float, order: int) -> float:
        if order:
            return 0.0
        return self.initial + (self.amplitude if t + _TOL_S >= self.time_s else 0.0)


@dataclass(frozen=True)
class Pulse:
    time_s: float
    duration_s: float
    amplitude: float

    def derivative(self, t: float, order: int) -> float:
        on = t + _TOL_S >= self.time_s and t + _TOL_S < self.time_s + self.duration_s
        return self.amplitude if (on and order == 0) else 0.0


@dataclass(frozen=True)
class Ramp:
    time_s: float
    slope_per_s: float
    end_time_s: float = math.inf

    def derivative(self, t: float, order: int) -> float:
        active = t + _TOL_S >= self.time_s
        if order == 0:
            return self.slope_per_s * max(0.0, min(t, self.end_time_s) - self.time_s) if active else 0.0
        if order == 1:
            return self.slope_per_s if active and t < self.end_time_s else 0.0
        return 0.0


@dataclass(frozen=True)
class Sine:
    amplitude: float
    frequency_rad_s: float
    phase_rad: float = 0.0
    offset: float = 0.0

    def derivative(self, t: float, order: int) -> float:
        w = self.frequency_rad_s
        value = self.amplitude * w ** order * math.sin(w * t + self.phase_rad + order * math.pi / 2)
        return value + (self.offset if order == 0 else 0.0)


class Table:
    """Piecewise-linear through (times_s, values); first derivative piecewise constant, higher ones zero."""

    def __init__(self, times_s: Sequence[float], values: Sequence[float]):
        self.times = np.asarray(times_s, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if self.times.ndim != 1 or len(self.times) < 1 or len(self.times) != len(self.values):
            raise ValueError("times_s and values must be lists of the same, non-zero length")
        if np.any(np.diff(self.times) < 0):
            raise ValueError("times_s must not decrease")

    def derivative(self, t: float, order: int) -> float:
        if order == 0:
            return float(np.interp(t, self.times, self.values))
        if order == 1 and len(self.times) > 1 and self.times[0] <= t < self.times[-1]:
            i = int(np.searchsorted(self.times, t, side="right")) - 1
            dt = self.times[i + 1] - self.times[i]
            return float((self.values[i + 1] - self.values[i]) / dt) if dt > 0 else 0.0
        return 0.0
