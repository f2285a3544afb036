"""Metrics as pure functions of a result DataFrame (columns `time`, `<instance>.<variable>`).

IAE, ITAE, ISE (eq. 42) are time integrals of the tracking error e = y - y_d over the recorded samples
(trapezoid rule, time measured from the first sample). The paper defines no chattering measure; these are
the total variation of u per second, the RMS of du/dt (finite differences) and max |u|.

Row 0 of a result holds the controller's output before its first step (0, never applied); rows 1..K hold
the controls u_0..u_{K-1} actually applied, so the measures of u use rows 1..K.
"""
from __future__ import annotations

import math
from pathlib import Path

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


class MetricsAccumulator:
    """Every metric over consecutive blocks of rows (t, e, u), carrying the last sample across blocks, so that
    a long result is scored from disk in bounded memory. One block gives exactly what the functions above
    give on the whole arrays. The settling band must be known first (it follows from e(0) and max |y_d|)."""

    def __init__(self, band: float):
        self.band = band
        self.t0 = self.e0 = self.t1 = None
        self.last = None  # (t, e, u) of the previous block's last row
        self.sums = dict(IAE=0.0, ITAE=0.0, ISE=0.0, tv=0.0, rate2=0.0)
        self.rates = 0
        self.max_u, self.excursion, self.max_e = 0.0, 0.0, 0.0
        self.t_end = None
        self.settle: float | None = 0.0  # None: the last sample outside the band is the latest one seen
        self.rows = 0

    def add(self, t: np.ndarray, e: np.ndarray, u: np.ndarray) -> None:
        if not len(t):
            return
        if self.t0 is None:
            self.t0, self.e0 = float(t[0]), float(e[0])
            tu, uu = t[1:], u[1:]  # row 0's u was never applied
            self.t1 = float(t[1]) if len(t) > 1 else None
        else:
            tu, uu = np.concatenate(([self.last[0]], t)), np.concatenate(([self.last[2]], u))
            if self.t1 is None:
                self.t1 = float(t[0])
        if self.settle is None:  # the previous block ended outside the band: this is the next sample
            self.settle = float(t[0]) - self.t0
        te, ee = (t, e) if self.last is None else (np.concatenate(([self.last[0]], t)),
                                                   np.concatenate(([self.last[1]], e)))
        abs_e = np.abs(ee)
        self.sums["IAE"] += _trapezoid(abs_e, te)
        self.sums["ITAE"] += _trapezoid((te - self.t0) * abs_e, te)
        self.sums["ISE"] += _trapezoid(ee * ee, te)
        if len(uu) > 1:
            self.sums["tv"] += float(np.sum(np.abs(np.diff(uu))))
            rate = np.diff(uu) / np.diff(tu)
            self.sums["rate2"] += float(np.sum(rate * rate))
            self.rates += len(rate)
        if len(u if self.last is not None else u[1:]):
            self.max_u = max(self.max_u, float(np.max(np.abs(u if self.last is not None else u[1:]))))
        self.max_e = max(self.max_e, float(np.max(np.abs(e))))
        self.excursion = max(self.excursion, float(np.max(-np.sign(self.e0) * e)))
        outside = np.nonzero(np.abs(e) > self.band)[0]
        if len(outside):
            last = outside[-1]
            self.settle = float(t[last + 1]) - self.t0 if last + 1 < len(t) else None
        self.last = (float(t[-1]), float(e[-1]), float(u[-1]))
        self.t_end = float(t[-1])
        self.rows += len(t)

    def result(self) -> dict[str, float]:
        if self.t0 is None:
            return {name: 0.0 for name in METRIC_NAMES}
        span = self.t_end - self.t1 if self.t1 is not None else 0.0
        return {"IAE": self.sums["IAE"], "ITAE": self.sums["ITAE"], "ISE": self.sums["ISE"],
                "tv_u_per_s": self.sums["tv"] / span if span > 0 else 0.0,
                "rms_du_dt": math.sqrt(self.sums["rate2"] / self.rates) if self.rates else 0.0,
                "max_abs_u": self.max_u,
                "overshoot": self.max_e if self.e0 == 0 else max(0.0, self.excursion),
                "settling_time_s": math.nan if self.settle is None else self.settle}


def _band(e0: float, max_yd: float, settle_band: float) -> float:
    return settle_band * (max(abs(e0), max_yd) or 1.0)


def compute_metrics(frame: pd.DataFrame, output: str = "plant.theta", control: str = "controller.u",
                    reference: str = "reference.y_d", settle_band: float = 0.02) -> dict[str, float]:
    """Every metric of a run. The settling band is settle_band times max(|e(0)|, max |y_d|)."""
    for column in ("time", output, control):
        if column not in frame:
            raise KeyError(f"the result has no column {column!r} (columns: {', '.join(frame.columns)})")
    t = frame["time"].to_numpy(dtype=float)
    e = tracking_error(frame, output, reference)
    u = frame[control].to_numpy(dtype=float)
    yd = frame[reference].to_numpy(dtype=float) if reference in frame else np.zeros_like(e)
    acc = MetricsAccumulator(_band(e[0] if len(e) else 0.0, float(np.max(np.abs(yd))) if len(yd) else 0.0,
                                   settle_band))
    acc.add(t, e, u)
    return acc.result()


class ResultFileError(ValueError):
    """A result file that cannot be scored: names the file and what is wrong with it."""

    def __init__(self, file: str, where: str, message: str):
        super().__init__(f"{file}: {where}: {message}")
        self.file, self.where, self.message = file, where, message


def _chunks(path: Path, chunk_rows: int):
    try:
        yield from pd.read_csv(path, chunksize=chunk_rows, dtype=float)
    except (OSError, UnicodeDecodeError) as err:
        raise ResultFileError(str(path), "(file)", f"cannot be read: {err}") from None
    except (ValueError, pd.errors.ParserError) as err:  # a non-number, a row with too many fields
        raise ResultFileError(str(path), "(content)", f"is not a table of numbers: {err}") from None


def metrics_from_csv(path: Path, output: str = "plant.theta", control: str = "controller.u",
                     reference: str = "reference.y_d", settle_band: float = 0.02,
                     chunk_rows: int = 8192) -> tuple[dict[str, float], int]:
    """The metrics of a result file read in chunks (two passes; bounded memory), and its row count. Refuses
    an empty file, a cut row, a value that is not finite and a time column that does not increase."""
    file = str(path)
    e0, max_yd, rows, previous_t = None, 0.0, 0, -math.inf
    for chunk in _chunks(path, chunk_rows):  # pass 1: check every value; the band's scale
        for column in ("time", output, control):
            if column not in chunk:
                raise ResultFileError(file, f"column {column}", f"missing (columns: {', '.join(chunk.columns)})")
        if not len(chunk):
            continue
        values = chunk.to_numpy()
        bad = ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ResultFileError(file, f"row {rows + row + 1}", f"{chunk.columns[col]} is missing or not finite "
                                  "(a cut row, or a run that emitted garbage)")
        t = chunk["time"].to_numpy()
        steps = np.diff(np.concatenate(([previous_t], t)))
        if (steps <= 0).any():
            row = int(np.argmax(steps <= 0))
            raise ResultFileError(file, f"row {rows + row + 1}", "time does not increase")
        previous_t = float(t[-1])
        e = tracking_error(chunk, output, reference)
        if e0 is None:
            e0 = float(e[0])
        if reference in chunk:
            max_yd = max(max_yd, float(np.max(np.abs(chunk[reference].to_numpy()))))
        rows += len(chunk)
    if not rows:
        raise ResultFileError(file, "(content)", "has no rows")
    acc = MetricsAccumulator(_band(e0, max_yd, settle_band))
    for chunk in _chunks(path, chunk_rows):  # pass 2: the metrics
        acc.add(chunk["time"].to_numpy(), tracking_error(chunk, output, reference), chunk[control].to_numpy())
    return acc.result(), rows


def first_raised_flag(path: Path, suffix: str = ".fallen", chunk_rows: int = 8192) -> tuple[str, float] | None:
    """The first Boolean output column ending in `suffix` that becomes true, and when (None if none does)."""
    columns = [c for c in pd.read_csv(path, nrows=0).columns if c.endswith(suffix)]
    if not columns:
        return None
    for chunk in pd.read_csv(path, usecols=["time", *columns], chunksize=chunk_rows):
        raised = chunk[columns].to_numpy() > 0.5
        if raised.any():
            row, col = np.argwhere(raised)[0]
            return columns[col], float(chunk["time"].iloc[row])
    return None
