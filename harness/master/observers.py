"""Observers: told `simulation_initialized` and `step_complete`; they record, they never steer."""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from itertools import chain
from typing import Protocol

import numpy as np
import pandas as pd

from hosmc.errors import DeadlineOverruns


class Observer(Protocol):
    """What the Execution tells an observer: a run starts (after initialization, at t_0), a step ended at t.
    The recorder among them is passed with `Execution.add_recorder`; it also gives `to_pandas()`."""

    def simulation_initialized(self, execution, t: float) -> None: ...

    def step_complete(self, execution, t: float) -> None: ...


class Recorder:
    """One row per communication point: `time`, every `<instance>.<output>` and every input the master set.

    Row k holds the outputs at t_k and the inputs that were held over the step that ended at t_k (for the
    row at t_0: the values after initialization). `signals` add columns computed from the row's time (the
    reference, for instance). Each step keeps the Execution's snapshot as it is (a few references); the
    table is assembled once, in `to_pandas`, so recording costs the loop almost nothing. With a `sink`
    (results.CsvStream), the rows are written out every `chunk_rows` rows, and at least every `flush_every_s`
    of wall time (a slow or real-time run killed loses at most that), then forgotten: memory stays bounded.
    The `taps` see the rows in blocks of exactly `chunk_rows` (the last one shorter), whenever they were
    written, so what they compute does not depend on the wall clock.
    """

    def __init__(self, signals: Mapping[str, Callable[[float], float]] | None = None, sink=None,
                 chunk_rows: int = 8192, taps: Sequence[Callable[[list[str], np.ndarray], None]] = (),
                 flush_every_s: float = 1.0):
        self.signals = dict(signals or {})
        self.sink, self.chunk_rows, self.flush_every_s = sink, chunk_rows, flush_every_s
        self.taps = list(taps)  # told the rows written to the sink (the metrics of a run as it streams)
        self.columns: list[str] = []
        self.times: list[float] = []
        self.snapshots: list[tuple[tuple, tuple]] = []
        self._untapped: list[np.ndarray] = []  # written, not yet shown to the taps (less than chunk_rows)
        self._flushed_at = time.monotonic()

    def simulation_initialized(self, execution, t: float) -> None:
        self.columns = ["time"] + execution.output_columns() + execution.input_columns() + list(self.signals)
        self.times, self.snapshots = [], []
        self.step_complete(execution, t)

    def step_complete(self, execution, t: float) -> None:
        self.times.append(t)
        self.snapshots.append(execution.snapshot())
        if self.sink is not None:
            kept = len(self.times)  # the clock is read every 256 rows only: the loop stays cheap
            if kept >= self.chunk_rows or (kept & 255 == 0
                                           and time.monotonic() - self._flushed_at > self.flush_every_s):
                self.flush()

    def flush(self, final: bool = False) -> None:
        """Write the rows kept so far to the sink and forget them; show the taps every whole block of
        chunk_rows (`final`: the rest too, the run is over)."""
        if self.times:
            block = self._block()
            self.sink.write(self.columns, block)
            if self.taps:
                self._untapped.append(block)
            self.times, self.snapshots = [], []
            self._flushed_at = time.monotonic()
        waiting = sum(len(b) for b in self._untapped)
        if self.taps and (waiting >= self.chunk_rows or (final and waiting)):
            rows = self._untapped[0] if len(self._untapped) == 1 else np.vstack(self._untapped)
            cut = len(rows) if final else len(rows) - len(rows) % self.chunk_rows
            for start in range(0, cut, self.chunk_rows):
                for tap in self.taps:
                    tap(self.columns, rows[start:start + self.chunk_rows])
            self._untapped = [rows[cut:]] if cut < len(rows) else []

    def _block(self) -> np.ndarray:
        count = len(self.times)
        blocks = [np.array(self.times, dtype=float).reshape(count, 1)]
        first = self.snapshots[0]
        for group in (0, 1):  # every slave's outputs, then every slave's inputs: the order of `columns`
            for index, values in enumerate(first[group]):
                flat = chain.from_iterable([snap[group][index] for snap in self.snapshots])
                blocks.append(np.fromiter(flat, dtype=float, count=count * len(values)).reshape(count, len(values)))
        blocks += [np.fromiter(map(f, self.times), dtype=float, count=count).reshape(count, 1)
                   for f in self.signals.values()]
        return np.hstack(blocks)

    def to_pandas(self) -> pd.DataFrame:
        """The rows not yet written to the sink (all of them without one)."""
        if not self.times:
            return pd.DataFrame(columns=self.columns)
        return pd.DataFrame(self._block(), columns=self.columns)


class RealTimePacer:
    """Paces every communication step to the wall clock (hardware-in-the-loop style): the step that ends
    at t completes no earlier than t / factor after the start. A step that completes after its deadline is
    an overrun; `lateness_s` keeps how late each one was.

    By default it waits by spinning, as a rig's real-time loop does: sleeping between steps leaves a cold
    core after each sleep, which slows the next doStep and makes overruns (docs/guide.md, "Hardware-in-the-loop
    use"). `busy_wait=False` sleeps and spins only the last 0.2 ms.
    """

    def __init__(self, factor: float = 1.0, busy_wait: bool = True, max_overruns: int | None = None):
        if not factor > 0:
            raise ValueError(f"the real-time factor must be positive, got {factor!r}")
        self.factor, self.spin_s = factor, float("inf") if busy_wait else 2e-4
        self.max_overruns = max_overruns  # more than this: the run ends (DeadlineOverruns)
        self.overruns, self.lateness_s, self._start = 0, [], 0.0

    def simulation_initialized(self, execution, t: float) -> None:
        self.overruns, self.lateness_s = 0, []
        self._t0, self._start = t, time.perf_counter()

    def step_complete(self, execution, t: float) -> None:
        deadline = self._start + (t - self._t0) / self.factor
        now = time.perf_counter()
        if now > deadline:
            self.overruns += 1
            self.lateness_s.append(now - deadline)
            if self.max_overruns is not None and self.overruns > self.max_overruns:
                raise DeadlineOverruns(self.overruns, self.max_overruns, t)
            return
        if deadline - now > self.spin_s:
            time.sleep(deadline - now - self.spin_s)
        while time.perf_counter() < deadline:  # the last fraction by spinning: sleep is too coarse
            pass


class ProgressDisplay:
    """Prints the simulated time, the real-time factor and the ETA to stderr about once a second."""

    def __init__(self, horizon_s: float, stream=sys.stderr, every_s: float = 1.0):
        self.horizon_s, self.stream, self.every_s = horizon_s, stream, every_s
        self._start = self._last = 0.0

    def simulation_initialized(self, execution, t: float) -> None:
        self._start = self._last = time.perf_counter()

    def step_complete(self, execution, t: float) -> None:
        now = time.perf_counter()
        if now - self._last >= self.every_s or t >= execution.stop_time_s - 1e-12:
            self._last = now
            elapsed = now - self._start
            done = (t - execution.start_time_s) / max(self.horizon_s, 1e-300)
            rate = (t - execution.start_time_s) / elapsed if elapsed > 0 else float("inf")
            eta = (execution.stop_time_s - t) / rate if rate > 0 else float("inf")
            self.stream.write(f"\r{execution.name}: t = {t:8.3f} s  {100 * done:5.1f} %  {rate:7.1f}x real time  "
                              f"ETA {eta:5.0f} s")
            if t >= execution.stop_time_s - 1e-12:
                self.stream.write("\n")
            self.stream.flush()
