"""The comparison's statistics on synthetic laws whose difference is known: the wording follows the interval."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hosmc.studies.statistics import NO_DIFFERENCE, bootstrap_interval, ratio_of, spread


def lognormal(median: float, n: int, seed: int) -> list[float]:
    return list(median * np.exp(np.random.default_rng(seed).normal(0.0, 0.3, n)))


def test_a_law_twice_as_good_beats_its_reference_and_the_reverse_is_said_the_other_way():
    good, reference = lognormal(0.05, 8, 1), lognormal(0.10, 8, 2)
    r = ratio_of(good, reference)
    assert r.ci_low < r.ratio < r.ci_high < 1.0 and r.ratio == pytest.approx(0.5, rel=0.3)
    assert r.verdict("A", "B") == "A beats B"
    assert ratio_of(reference, good).verdict("B", "A") == "A beats B"


def test_two_laws_of_one_distribution_are_no_difference_detected():
    same = [ratio_of(lognormal(0.07, 6, s), lognormal(0.07, 6, s + 100)) for s in range(20)]
    verdicts = [r.verdict("A", "B") for r in same]
    assert verdicts.count(NO_DIFFERENCE) >= 17  # a 95 % interval: about one in twenty may miss
    assert all(v in (NO_DIFFERENCE, "A beats B", "B beats A") for v in verdicts)


def test_the_interval_covers_the_known_ratio_about_as_often_as_it_says():
    covered = sum(r.ci_low <= 0.8 <= r.ci_high for r in
                  (ratio_of(lognormal(0.08, 10, s), lognormal(0.10, 10, 1000 + s), resamples=1000)
                   for s in range(100)))
    assert 85 <= covered <= 100  # percentile intervals from 10 samples run a little narrow


def test_spread_and_intervals_are_reproducible_and_say_too_few_seeds():
    values = lognormal(0.06, 7, 3)
    assert spread(values) == spread(values) and bootstrap_interval(values) == bootstrap_interval(values)
    s = spread(values + [math.nan])
    assert s.seeds == 7 and s.low <= s.q1 <= s.median <= s.q3 <= s.high and s.ci_low <= s.median <= s.ci_high
    assert ratio_of([0.05], [0.07, 0.08]).verdict("A", "B") == "too few seeds to compare A with B"
    assert ratio_of([math.nan] * 3, [0.07, 0.08]).verdict("A", "B") == "A found nothing within the budget"
    assert ratio_of([0.05, 0.06], []).verdict("A", "B") == "B found nothing within the budget"
    assert math.isnan(ratio_of([], [0.1]).ratio)
