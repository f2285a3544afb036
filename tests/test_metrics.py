"""Each metric against a case computed by hand."""
import math

import numpy as np
import pandas as pd
import pytest

from hosmc.studies.metrics import compute_metrics, iae, ise, itae, overshoot, settling_time


def test_integrals_of_a_constant_error():
    t = np.array([0.0, 1.0, 2.0])
    e = np.array([1.0, 1.0, 1.0])
    assert iae(t, e) == 2.0 and ise(t, e) == 2.0
    assert itae(t, e) == 2.0  # trapezoid of t: (0 + 1) / 2 + (1 + 2) / 2


def test_integrals_use_the_absolute_value_and_time_from_the_start():
    t = np.array([10.0, 11.0, 12.0])
    e = np.array([-2.0, 0.0, 2.0])
    assert iae(t, e) == 2.0 and ise(t, e) == 4.0
    assert itae(t, e) == 0.5 * (0 * 2 + 1 * 0) + 0.5 * (1 * 0 + 2 * 2)


def test_chattering_measures_skip_the_row_before_the_first_step():
    frame = pd.DataFrame({"time": [0.0, 1.0, 2.0, 3.0], "plant.theta": [1.0, 0.5, -0.2, 0.1],
                          "controller.u": [0.0, 1.0, -1.0, 0.0], "reference.y_d": [0.0] * 4})
    m = compute_metrics(frame)
    assert m["tv_u_per_s"] == 1.5  # |-1 - 1| + |0 - -1| over 2 s
    assert m["rms_du_dt"] == pytest.approx(math.sqrt((4 + 1) / 2))
    assert m["max_abs_u"] == 1.0
    assert m["overshoot"] == pytest.approx(0.2)
    assert math.isnan(m["settling_time_s"])  # band 0.02 |e(0)|: still outside at the end


def test_settling_time():
    t = np.arange(5.0)
    assert settling_time(t, np.array([1.0, 0.5, 0.2, 0.01, 0.0]), 0.1) == 3.0
    assert settling_time(t, np.array([0.0, 0.0, 0.0, 0.0, 0.0]), 0.1) == 0.0
    assert math.isnan(settling_time(t, np.array([1.0, 0.0, 0.0, 0.0, 0.5]), 0.1))


def test_overshoot_against_the_initial_error():
    assert overshoot(np.array([-1.0, -0.2, 0.3, 0.0])) == pytest.approx(0.3)
    assert overshoot(np.array([1.0, 0.5, 0.1])) == 0.0


def test_reference_is_subtracted_and_missing_columns_named():
    frame = pd.DataFrame({"time": [0.0, 1.0], "plant.theta": [1.0, 1.0], "controller.u": [0.0, 0.0],
                          "reference.y_d": [1.0, 0.0]})
    assert compute_metrics(frame)["IAE"] == 0.5
    with pytest.raises(KeyError, match="controller.v"):
        compute_metrics(frame, control="controller.v")
