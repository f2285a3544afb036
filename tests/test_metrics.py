"""Each metric against a case computed by hand, and the one streaming implementation against itself in blocks."""
import math

import numpy as np
import pandas as pd
import pytest

from hosmc.studies.metrics import MetricsAccumulator, MetricsTap, compute_metrics


def scored(t, e, u=None, yd=None, band=0.02):
    """The metrics of samples of the error e (y = e, y_d = 0 unless given)."""
    t, e = np.asarray(t, float), np.asarray(e, float)
    frame = pd.DataFrame({"time": t, "plant.theta": e + (0 if yd is None else np.asarray(yd, float)),
                          "controller.u": np.zeros_like(t) if u is None else np.asarray(u, float),
                          "reference.y_d": np.zeros_like(t) if yd is None else np.asarray(yd, float)})
    return compute_metrics(frame, "plant.theta", "controller.u", settle_band=band)


def test_integrals_of_a_constant_error():
    m = scored([0.0, 1.0, 2.0], [1.0, 1.0, 1.0])
    assert m["IAE"] == 2.0 and m["ISE"] == 2.0
    assert m["ITAE"] == 2.0  # trapezoid of t: (0 + 1) / 2 + (1 + 2) / 2


def test_integrals_use_the_absolute_value_and_time_from_the_start():
    m = scored([10.0, 11.0, 12.0], [-2.0, 0.0, 2.0])
    assert m["IAE"] == 2.0 and m["ISE"] == 4.0
    assert m["ITAE"] == 0.5 * (0 * 2 + 1 * 0) + 0.5 * (1 * 0 + 2 * 2)


def test_chattering_measures_skip_the_row_before_the_first_step():
    frame = pd.DataFrame({"time": [0.0, 1.0, 2.0, 3.0], "plant.theta": [1.0, 0.5, -0.2, 0.1],
                          "controller.u": [0.0, 1.0, -1.0, 0.0], "reference.y_d": [0.0] * 4})
    m = compute_metrics(frame, "plant.theta", "controller.u")
    assert m["tv_u_per_s"] == 1.5  # |-1 - 1| + |0 - -1| over 2 s
    assert m["rms_du_dt"] == pytest.approx(math.sqrt((4 + 1) / 2))
    assert m["max_abs_u"] == 1.0
    assert m["overshoot"] == pytest.approx(0.2)
    assert math.isnan(m["settling_time_s"])  # band 0.02 |e(0)|: still outside at the end


def test_settling_time():
    t = np.arange(5.0)
    assert scored(t, [1.0, 0.5, 0.2, 0.01, 0.0], band=0.1)["settling_time_s"] == 3.0
    assert scored(t, [0.0, 0.0, 0.0, 0.0, 0.0], band=0.1)["settling_time_s"] == 0.0
    assert math.isnan(scored(t, [1.0, 0.0, 0.0, 0.0, 0.5], band=0.1)["settling_time_s"])


def test_the_settling_band_follows_the_reference_seen_later():
    """The band is 0.1 x max(|e(0)|, max |y_d|): a reference that grows late widens it for the whole run."""
    t = np.arange(6.0)
    e = [0.1, 0.05, 0.3, 0.2, 0.0, 0.0]
    assert scored(t, e, band=0.1)["settling_time_s"] == 4.0  # band 0.01: last outside at t = 3
    yd = [0.0, 0.0, 0.0, 0.0, 0.0, 4.0]  # band 0.4: never outside
    assert scored(t, e, yd=yd, band=0.1)["settling_time_s"] == 0.0


def test_overshoot_against_the_initial_error():
    assert scored(np.arange(4.0), [-1.0, -0.2, 0.3, 0.0])["overshoot"] == pytest.approx(0.3)
    assert scored(np.arange(3.0), [1.0, 0.5, 0.1])["overshoot"] == 0.0


def test_reference_is_subtracted_and_missing_columns_named():
    frame = pd.DataFrame({"time": [0.0, 1.0], "plant.theta": [1.0, 1.0], "controller.u": [0.0, 0.0],
                          "reference.y_d": [1.0, 0.0]})
    assert compute_metrics(frame, "plant.theta", "controller.u")["IAE"] == 0.5
    with pytest.raises(KeyError, match="controller.v"):
        compute_metrics(frame, "plant.theta", "controller.v")


@pytest.mark.parametrize("seed", range(6))
def test_blocks_give_the_metrics_of_the_whole(seed):
    """Streamed in blocks of any sizes, the accumulator gives the whole arrays' numbers: the settling time,
    maxima and overshoot exactly, the sums to rounding (they are summed in another order)."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 400))
    t = np.cumsum(rng.uniform(0.001, 0.01, k))
    e = np.exp(-t * rng.uniform(0, 200)) * np.sin(rng.uniform(1, 80) * t) + rng.normal(0, 1e-3, k) * rng.integers(0, 2)
    u, yd = rng.normal(0, 10, k), rng.uniform(0, 0.3) * np.sin(t)
    whole = MetricsAccumulator(0.05)
    whole.add(t, e, u, yd)
    parts = MetricsAccumulator(0.05)
    cuts = np.sort(rng.choice(np.arange(1, k), size=min(k - 1, int(rng.integers(0, 12))), replace=False))
    for a, b in zip(np.concatenate(([0], cuts)), np.concatenate((cuts, [k]))):
        parts.add(t[a:b], e[a:b], u[a:b], yd[a:b])
    one, many = whole.result(), parts.result()
    for key in ("settling_time_s", "max_abs_u", "overshoot"):
        assert one[key] == many[key] or (math.isnan(one[key]) and math.isnan(many[key])), key
    for key in ("IAE", "ITAE", "ISE", "tv_u_per_s", "rms_du_dt"):
        assert many[key] == pytest.approx(one[key], rel=1e-12, abs=1e-300), key


def test_the_tap_scores_blocks_of_rows_and_reports_a_missing_column_after_the_run():
    columns = ["time", "plant.theta", "controller.u", "reference.y_d"]
    rows = np.array([[0.0, 1.0, 0.0, 0.0], [1.0, 0.5, 1.0, 0.0], [2.0, -0.2, -1.0, 0.0], [3.0, 0.1, 0.0, 0.0]])
    tap = MetricsTap("plant.theta", "controller.u")
    tap(columns, rows[:3])
    tap(columns, rows[3:])
    assert tap.result() == compute_metrics(pd.DataFrame(rows, columns=columns), "plant.theta", "controller.u")
    wrong = MetricsTap("plant.x", "controller.u")
    wrong(columns, rows)  # never raises inside a run
    with pytest.raises(KeyError, match="plant.x"):
        wrong.result()


@pytest.mark.parametrize("zeta,t_step,initial,amplitude", [(0.3, 0.0, 0.0, 1.0), (0.5, 2.0, 0.2, -0.7),
                                                           (0.9, 1.234, -1.0, 2.5), (0.15, 0.5, 0.0, 1.0)])
def test_step_metrics_are_python_controls(zeta, t_step, initial, amplitude):
    """A second-order step response that starts after t = 0 from a non-zero level: overshoot in percent of the
    step, rise time (10-90 %) and 2 % settling time, measured from the step's instant, equal step_info's."""
    import control  # python-control, a test dependency ([test] extra)

    w = 4.0
    t = np.round(np.arange(0.0, t_step + 12.0, 0.001), 9)
    sys2 = control.tf([w * w], [1.0, 2 * zeta * w, w * w])
    after = t[t + 1e-9 >= t_step] - t_step
    _, step = control.step_response(sys2, after)
    y = np.concatenate((np.full(len(t) - len(after), initial), initial + amplitude * step))
    yd = np.where(t + 1e-9 >= t_step, initial + amplitude, initial)
    frame = pd.DataFrame({"time": t, "plant.y": y, "controller.u": np.zeros_like(t), "reference.y_d": yd})
    ours = compute_metrics(frame, "plant.y", "controller.u", step=(t_step, initial, amplitude))
    theirs = control.step_info(y[-len(after):] - initial, after, yfinal=amplitude, SettlingTimeThreshold=0.02)
    assert ours["step_overshoot_percent"] == pytest.approx(theirs["Overshoot"], rel=1e-9, abs=1e-9)
    assert ours["step_rise_time_s"] == pytest.approx(theirs["RiseTime"], abs=1e-9)
    assert ours["step_settling_time_s"] == pytest.approx(theirs["SettlingTime"], abs=1e-9)
    assert ours["step_settling_band"] == 0.02
    if zeta < 0.5:
        assert ours["step_overshoot_percent"] > 10  # the case the old measure reported as the step itself
    if t_step > 0:
        assert math.isnan(ours["overshoot"])  # e(0) = 0: no initial error to overshoot
