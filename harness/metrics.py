"""Metrics as pure functions of a result DataFrame (columns `time`, `<instance>.<variable>`).

IAE, ITAE, ISE (eq. 42) are time integrals of the tracking error e = y - y_d over the recorded samples
(trapezoid rule, time measured from the first sample). The paper defines no chattering measure; these are
the total variation of u per second, the RMS of du/dt (finite differences) and max |u|.

Row 0 of a result holds the controller's output before its first step (0, never applied); rows 1..K hold
the controls u_0..u_{K-1} actually applied, so the measures of u use rows 1..K.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

METRIC_NAMES = ("IAE", "ITAE", "ISE", "tv_u_per_s", "rms_du_dt", "max_abs_u", "overshoot", "settling_time_s")


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of |e| dt."""
    return _trapezoid(np.abs(e), t)


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of (t - t_0) |e| dt."""
    return _trapezoid((t - t[0]) * np.abs(e), t) if len(t) else 0.0


def ise(t: np.ndarray, e: np.ndarray) -> float:
    """Integral of e^2 dt."""
    return _trapezoid(e * e, t)


def total_variation_per_s(t: np.ndarray, u: np.ndarray) -> float:
    """sum |u_{k+1} - u_k| divided by the horizon: how much the actuator travels per second."""
    span = t[-1] - t[0] if len(t) > 1 else 0.0
    return float(np.sum(np.abs(np.diff(u))) / span) if span > 0 else 0.0


def rms_rate(t: np.ndarray, u: np.ndarray) -> float:
    """RMS of du/dt by finite differences."""
    if len(t) < 2:
        return 0.0
    rate = np.diff(u) / np.diff(t)
    return float(np.sqrt(np.mean(rate * rate)))


def overshoot(e: np.ndarray) -> float:
    """Largest excursion past the reference, against the sign of the initial error (0 if it never crosses)."""
    if len(e) == 0 or e[0] == 0:
        return float(np.max(np.abs(e))) if len(e) else 0.0
    return float(max(0.0, np.max(-np.sign(e[0]) * e)))


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """The first time after which |e| stays within `band` to the end (NaN when it ends outside)."""
    outside = np.nonzero(np.abs(e) > band)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    return float(t[last + 1] - t[0]) if last + 1 < len(t) else math.nan


def tracking_error(frame: pd.DataFrame, output: str, reference: str = "reference.y_d") -> np.ndarray:
    y = frame[output].to_numpy(dtype=float)
    yd = frame[reference].to_numpy(dtype=float) if reference in frame else np.zeros_like(y)
    return y - yd


def compute_metrics(frame: pd.DataFrame, output: str = "plant.theta", control: str = "controller.u",
                    reference: str = "reference.y_d", settle_band: float = 0.02) -> dict[str, float]:
    """Every metric of a run. The settling band is settle_band times max(|e(0)|, max |y_d|)."""
    for column in ("time", output, control):
        if column not in frame:
            raise KeyError(f"the result has no column {column!r} (columns: {', '.join(frame.columns)})")
    t = frame["time"].to_numpy(dtype=float)
    e = tracking_error(frame, output, reference)
    u = frame[control].to_numpy(dtype=float)[1:]
    yd = frame[reference].to_numpy(dtype=float) if reference in frame else np.zeros_like(e)
    scale = max(abs(e[0]) if len(e) else 0.0, float(np.max(np.abs(yd))) if len(yd) else 0.0) or 1.0
    return {"IAE": iae(t, e), "ITAE": itae(t, e), "ISE": ise(t, e), "tv_u_per_s": total_variation_per_s(t[1:], u),
            "rms_du_dt": rms_rate(t[1:], u), "max_abs_u": float(np.max(np.abs(u))) if len(u) else 0.0,
            "overshoot": overshoot(e), "settling_time_s": settling_time(t, e, settle_band * scale)}
