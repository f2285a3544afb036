"""Metrics of a run, computed in one streaming pass over its rows (columns `time`, `<instance>.<variable>`).

IAE, ITAE, ISE (eq. 42) are time integrals of the tracking error e = y - y_d over the recorded samples
(trapezoid rule, time measured from the first sample). The paper defines no chattering measure; these are
the total variation of u per second, the RMS of du/dt (finite differences) and max |u|.

Row 0 of a result holds the controller's output before its first step (0, never applied); rows 1..K hold
the controls u_0..u_{K-1} actually applied, so the measures of u use rows 1..K.

One implementation serves a frame in memory, a file read in chunks and a run as it streams (MetricsTap):
MetricsAccumulator takes consecutive blocks of rows. The settling band (settle_band times max(|e(0)|,
max |y_d|)) is known only at the end, so the accumulator keeps the samples that could still be the last
one outside it: those larger than every later |e| and than the smallest band possible so far.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

METRIC_NAMES = ("IAE", "ITAE", "ISE", "tv_u_per_s", "rms_du_dt", "max_abs_u", "overshoot", "settling_time_s")
REFERENCE_COLUMN = "reference.y_d"


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def tracking_error(frame: pd.DataFrame, output: str, reference: str = REFERENCE_COLUMN) -> np.ndarray:
    y = frame[output].to_numpy(dtype=float)
    yd = frame[reference].to_numpy(dtype=float) if reference in frame else np.zeros_like(y)
    return y - yd


STEP_NAMES = ("step_overshoot_percent", "step_rise_time_s", "step_settling_time_s", "step_settling_band")


class StepResponse:
    """python-control's step_info, streamed, for a step of the reference from `initial` by `amplitude` at
    `time_s`, measured from that instant on z = y - initial: overshoot in percent of the step, rise time
    from 10 % to 90 % of it, settling time to stay within `band` (relative to the step) to the end."""

    def __init__(self, time_s: float, initial: float, amplitude: float, band: float = 0.02):
        self.time_s, self.initial, self.amplitude, self.band = time_s, initial, amplitude, band
        self.sign = 1.0 if amplitude > 0 else -1.0
        self.t_low = self.t_high = None  # the first samples at 10 % and 90 % of the step
        self.peak = -math.inf  # max of sign * z
        self.settle: float | None = 0.0  # None: the latest sample seen is outside the band
        self.seen = False

    def add(self, t: np.ndarray, y: np.ndarray) -> None:
        on = t + 1e-9 >= self.time_s  # the Step signal's own switching rule, to a tolerance
        if not on.any():
            return
        t, z = t[on], y[on] - self.initial
        if self.settle is None:
            self.settle = float(t[0]) - self.time_s
        self.seen = True
        a, s = self.amplitude, self.sign
        for name, fraction in (("t_low", 0.1), ("t_high", 0.9)):
            if getattr(self, name) is None:
                reached = np.nonzero(s * (z - fraction * a) >= 0)[0]
                if len(reached):
                    setattr(self, name, float(t[reached[0]]))
        self.peak = max(self.peak, float(np.max(s * z)))
        outside = np.nonzero(np.abs(z / a - 1.0) >= self.band)[0]
        if len(outside):
            last = outside[-1]
            self.settle = float(t[last + 1]) - self.time_s if last + 1 < len(t) else None

    def result(self) -> dict[str, float]:
        if not self.seen:
            return {name: math.nan for name in STEP_NAMES[:-1]} | {"step_settling_band": self.band}
        excess = abs(self.peak) - abs(self.amplitude)
        rise = self.t_high - self.t_low if self.t_low is not None and self.t_high is not None else math.nan
        return {"step_overshoot_percent": abs(100.0 * excess / self.amplitude) if excess > 0 else 0.0,
                "step_rise_time_s": rise,
                "step_settling_time_s": math.nan if self.settle is None else self.settle,
                "step_settling_band": self.band}


class MetricsAccumulator:
    """Every metric over consecutive blocks of rows (t, e, u, y_d), carrying the last sample across blocks, so
    that a long result is scored in bounded memory. One block gives the same numbers as the whole arrays."""

    def __init__(self, settle_band: float = 0.02, step: tuple | None = None):
        self.settle_band = settle_band
        # a step reference (time_s, initial, amplitude): python-control's step metrics beside (StepResponse)
        self.step = StepResponse(*step, band=settle_band) if step is not None and step[2] != 0 else None
        self.t0 = self.e0 = self.t1 = None
        self.last = None  # (t, e, u) of the previous block's last row
        self.sums = dict(IAE=0.0, ITAE=0.0, ISE=0.0, tv=0.0, rate2=0.0)
        self.rates = 0
        self.max_u, self.excursion, self.max_yd = 0.0, 0.0, 0.0
        self.t_end = None
        # the samples that may be the last one outside the band: |e| strictly above every later |e| (and above
        # the smallest band possible so far), with the time of the sample after each (None: there is none yet)
        self._peaks: list[np.ndarray] = []
        self._after: list[np.ndarray] = []
        self.rows = 0

    def _floor(self) -> float:
        """The smallest the band can still be: it only grows with max |y_d|."""
        return self.settle_band * (max(abs(self.e0), self.max_yd) or 1.0) if self.max_yd or self.e0 else 0.0

    def _keep_peaks(self, t: np.ndarray, abs_e: np.ndarray) -> None:
        later = np.maximum.accumulate(abs_e[::-1])[::-1]  # max |e| from each sample to the block's end
        beyond = np.append(later[1:], -np.inf)
        keep = np.nonzero(abs_e > beyond)[0]
        block_max = later[0]
        while self._peaks and self._peaks[-1][-1] <= block_max:  # overtaken by a later, larger sample
            values = self._peaks[-1]
            cut = int(np.searchsorted(-values, -block_max, side="left"))  # values decrease: keep those above
            if cut == 0:
                self._peaks.pop(), self._after.pop()
            else:
                self._peaks[-1], self._after[-1] = values[:cut], self._after[-1][:cut]
                break
        if self._after and len(self._after[-1]) and np.isnan(self._after[-1][-1]):
            self._after[-1][-1] = t[0]  # the previous block's last sample: this block's first follows it
        after = np.append(t[1:], np.nan)[keep]
        floor = self._floor()
        values = abs_e[keep]
        self._peaks.append(values[values > floor])
        self._after.append(after[values > floor])
        self._peaks = [p for p in self._peaks if len(p)]
        self._after = [a for a in self._after if len(a)]

    def add(self, t: np.ndarray, e: np.ndarray, u: np.ndarray, yd: np.ndarray | None = None,
            y: np.ndarray | None = None) -> None:
        if not len(t):
            return
        if self.step is not None:
            self.step.add(t, y if y is not None else e + (yd if yd is not None else 0.0))
        if self.t0 is None:
            self.t0, self.e0 = float(t[0]), float(e[0])
            tu, uu = t[1:], u[1:]  # row 0's u was never applied
            self.t1 = float(t[1]) if len(t) > 1 else None
        else:
            tu, uu = np.concatenate(([self.last[0]], t)), np.concatenate(([self.last[2]], u))
            if self.t1 is None:
                self.t1 = float(t[0])
        if yd is not None and len(yd):
            self.max_yd = max(self.max_yd, float(np.max(np.abs(yd))))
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
        self.excursion = max(self.excursion, float(np.max(-np.sign(self.e0) * e)))
        self._keep_peaks(t, np.abs(e))
        self.last = (float(t[-1]), float(e[-1]), float(u[-1]))
        self.t_end = float(t[-1])
        self.rows += len(t)

    def band(self) -> float:
        """The settling band: settle_band times max(|e(0)|, max |y_d|) (times 1 when both are 0)."""
        return self.settle_band * (max(abs(self.e0 or 0.0), self.max_yd) or 1.0)

    def _settling_time(self) -> float:
        band = self.band()
        for values, after in zip(reversed(self._peaks), reversed(self._after)):
            outside = np.nonzero(values > band)[0]  # values decrease within a segment and across segments
            if len(outside):
                t_next = after[outside[-1]]
                return math.nan if np.isnan(t_next) else float(t_next) - self.t0
        return 0.0

    def result(self) -> dict[str, float]:
        if self.t0 is None:
            return {name: 0.0 for name in METRIC_NAMES}
        span = self.t_end - self.t1 if self.t1 is not None else 0.0
        return {"IAE": self.sums["IAE"], "ITAE": self.sums["ITAE"], "ISE": self.sums["ISE"],
                "tv_u_per_s": self.sums["tv"] / span if span > 0 else 0.0,
                "rms_du_dt": math.sqrt(self.sums["rate2"] / self.rates) if self.rates else 0.0,
                "max_abs_u": self.max_u,
                # past the reference against the sign of e(0); with no initial error there is none to overshoot (a
                # step of the reference has the step_* metrics instead)
                "overshoot": math.nan if self.e0 == 0 else max(0.0, self.excursion),
                "settling_time_s": self._settling_time(),
                **(self.step.result() if self.step is not None else {})}


def compute_metrics(frame: pd.DataFrame, output: str, control: str, reference: str = REFERENCE_COLUMN,
                    settle_band: float = 0.02, step: tuple | None = None) -> dict[str, float]:
    """Every metric of a run's rows in memory. The settling band is settle_band times max(|e(0)|, max |y_d|)."""
    for column in ("time", output, control):
        if column not in frame:
            raise KeyError(f"the result has no column {column!r} (columns: {', '.join(frame.columns)})")
    acc = MetricsAccumulator(settle_band, step)
    acc.add(frame["time"].to_numpy(dtype=float), tracking_error(frame, output, reference),
            frame[control].to_numpy(dtype=float),
            frame[reference].to_numpy(dtype=float) if reference in frame else None,
            frame[output].to_numpy(dtype=float))
    return acc.result()


def scored(frame: pd.DataFrame, spec) -> dict[str, float]:
    """The metrics of a run's rows as its scenario's MetricsSpec (config/scenario.py) says to score them."""
    return compute_metrics(frame, spec.output, spec.control, settle_band=spec.settle_band, step=spec.step)


class MetricsTap:
    """The metrics of a run as its rows stream by (Recorder `taps`): no result file is read back. A missing
    column is kept and raised by `result()`, never inside the run."""

    def __init__(self, output: str, control: str, reference: str = REFERENCE_COLUMN, settle_band: float = 0.02,
                 step: tuple | None = None):
        self.output, self.control, self.reference = output, control, reference
        self.accumulator = MetricsAccumulator(settle_band, step)
        self.error: KeyError | None = None

    def __call__(self, columns: list[str], block: np.ndarray) -> None:
        if self.error is not None:
            return
        index = {c: i for i, c in enumerate(columns)}
        for column in ("time", self.output, self.control):
            if column not in index:
                self.error = KeyError(f"the result has no column {column!r} (columns: {', '.join(columns)})")
                return
        yd = block[:, index[self.reference]] if self.reference in index else None
        y = block[:, index[self.output]]
        self.accumulator.add(block[:, 0], y - (yd if yd is not None else 0.0), block[:, index[self.control]], yd, y)

    @classmethod
    def of(cls, spec) -> MetricsTap:
        """The tap for a scenario's MetricsSpec."""
        return cls(spec.output, spec.control, settle_band=spec.settle_band, step=spec.step)

    def result(self) -> dict[str, float]:
        """The metrics ({} for fewer than two rows)."""
        if self.error is not None:
            raise self.error
        return self.accumulator.result() if self.accumulator.rows > 1 else {}


class FlagTap:
    """The first Boolean output column ending in `suffix` that becomes true, and when (`raised`, else None)."""

    def __init__(self, suffix: str = ".fallen"):
        self.suffix, self.raised = suffix, None

    def __call__(self, columns: list[str], block: np.ndarray) -> None:
        if self.raised is not None:
            return
        flags = [i for i, c in enumerate(columns) if c.endswith(self.suffix)]
        if flags:
            up = block[:, flags] > 0.5
            if up.any():
                row, col = np.argwhere(up)[0]
                self.raised = (columns[flags[col]], float(block[row, 0]))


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


def metrics_from_csv(path: Path, output: str, control: str,
                     reference: str = REFERENCE_COLUMN, settle_band: float = 0.02,
                     chunk_rows: int = 8192, step: tuple | None = None) -> tuple[dict[str, float], int]:
    """The metrics of a result file read in chunks (one pass; bounded memory), and its row count. Refuses
    an empty file, a cut row, a value that is not finite and a time column that does not increase."""
    file = str(path)
    rows, previous_t = 0, -math.inf
    acc = MetricsAccumulator(settle_band, step)
    for chunk in _chunks(path, chunk_rows):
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
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below, by name
            acc.add(t, tracking_error(chunk, output, reference), chunk[control].to_numpy(),
                    chunk[reference].to_numpy() if reference in chunk else None, chunk[output].to_numpy())
        rows += len(chunk)
    if not rows:
        raise ResultFileError(file, "(content)", "has no rows")
    result = acc.result()
    for name, column in (("IAE", output), ("ISE", output), ("tv_u_per_s", control)):
        if not math.isfinite(result[name]):  # finite values whose integral overflows a double
            raise ResultFileError(file, f"column {column}", f"its values are so large that {name} overflows a "
                                  "double: these are not the results of a run this scores")
    return result, rows
