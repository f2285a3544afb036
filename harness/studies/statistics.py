"""What a comparison of tuned laws may claim: per law the spread of its best IAE over independent tuning
seeds, and against a reference law the ratio of their geometric means with a bootstrap confidence interval.
A claim "X beats Y" is made only where the interval excludes 1; otherwise the words are "no difference
detected at this effort".

Why the bootstrap: with five to ten seeds per law, the best-of-search IAE is far from normal (one unlucky seed
doubles it), and percentile intervals of the median and of the ratio need no such assumption.
Every resampling is seeded: the same inputs give the same intervals.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RESAMPLES = 4000
LEVEL = 0.95
NO_DIFFERENCE = "no difference detected at this effort"


def bootstrap_interval(values: Sequence[float], statistic=np.median, resamples: int = RESAMPLES,
                       level: float = LEVEL, seed: int = 0) -> tuple[float, float]:
    """The percentile bootstrap interval of `statistic` over `values` (NaN, NaN for fewer than two)."""
    a = np.asarray(values, dtype=float)
    if a.size < 2:
        return (math.nan, math.nan)
    draws = np.random.default_rng(seed).integers(0, a.size, size=(resamples, a.size))
    stats = np.apply_along_axis(statistic, 1, a[draws])
    tail = (1.0 - level) / 2.0
    return (float(np.quantile(stats, tail)), float(np.quantile(stats, 1.0 - tail)))


def geometric_mean(values) -> float:
    return float(np.exp(np.mean(np.log(values))))


@dataclass(frozen=True)
class Spread:
    """One law's best IAE over its seeds."""

    seeds: int
    median: float
    low: float  # min
    high: float  # max
    q1: float
    q3: float
    ci_low: float  # bootstrap interval of the median
    ci_high: float


def spread(values: Sequence[float], seed: int = 0) -> Spread:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return Spread(0, *([math.nan] * 7))
    lo, hi = bootstrap_interval(a, np.median, seed=seed)
    return Spread(int(a.size), float(np.median(a)), float(a.min()), float(a.max()), float(np.quantile(a, 0.25)),
                  float(np.quantile(a, 0.75)), lo, hi)


@dataclass(frozen=True)
class Ratio:
    """law / reference: the ratio of their geometric-mean best IAE, and its bootstrap interval."""

    seeds: tuple[int, int]  # of the law, of the reference
    ratio: float
    ci_low: float
    ci_high: float

    def verdict(self, law: str, reference: str) -> str:
        if min(self.seeds) == 0:  # no ratio at all: say whose search found nothing, not "too few seeds"
            return f"{law if self.seeds[0] == 0 else reference} found nothing within the budget"
        if min(self.seeds) < 2 or not (math.isfinite(self.ci_low) and math.isfinite(self.ci_high)):
            return f"too few seeds to compare {law} with {reference}"
        if self.ci_high < 1.0:
            return f"{law} beats {reference}"
        if self.ci_low > 1.0:
            return f"{reference} beats {law}"
        return NO_DIFFERENCE


def ratio_of(law: Sequence[float], reference: Sequence[float], resamples: int = RESAMPLES, level: float = LEVEL,
             seed: int = 0) -> Ratio:
    """gm(law) / gm(reference) over the finite, positive values of each. Each law's seeds are independent
    searches (seed i of one law shares nothing with seed i of another), so the interval resamples each law's
    seeds on its own, not pairs."""
    a = np.asarray([v for v in law if math.isfinite(v) and v > 0], dtype=float)
    b = np.asarray([v for v in reference if math.isfinite(v) and v > 0], dtype=float)
    if a.size == 0 or b.size == 0:
        return Ratio((int(a.size), int(b.size)), math.nan, math.nan, math.nan)
    point = geometric_mean(a) / geometric_mean(b)
    if min(a.size, b.size) < 2:
        return Ratio((int(a.size), int(b.size)), point, math.nan, math.nan)
    rng = np.random.default_rng(seed)
    la, lb = np.log(a), np.log(b)
    draws = np.exp(la[rng.integers(0, a.size, (resamples, a.size))].mean(axis=1)
                   - lb[rng.integers(0, b.size, (resamples, b.size))].mean(axis=1))
    tail = (1.0 - level) / 2.0
    return Ratio((int(a.size), int(b.size)), point, float(np.quantile(draws, tail)),
                 float(np.quantile(draws, 1.0 - tail)))
