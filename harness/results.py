"""Results on disk: rows streamed during a run in bounded memory, and result + metrics committed together.

A run writes `.result.csv.partial` as it goes (chunks of rows, so memory does not grow with the horizon)
and `metrics.json` last. The commit is ordered so that no kill leaves a result that looks complete: both
new files are written in full and synced under temporary names, the old metrics.json is removed, then
result.csv and metrics.json are renamed into place. A full disk fails before anything old is touched.
JSON is strict: a non-finite number is written as null, with the reason beside it.
"""
from __future__ import annotations

import json
import math
import os
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

PARTIAL = ".result.csv.partial"


class CsvStream:
    """Appends blocks of rows to a partial CSV file; pandas formats the numbers, as `DataFrame.to_csv`."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows = 0
        self._file = open(self.path, "w", newline="")
        self._header = True

    def write(self, columns: list[str], block: np.ndarray) -> None:
        pd.DataFrame(block, columns=columns).to_csv(self._file, index=False, header=self._header)
        self._header = False
        self.rows += len(block)
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def abandon(self) -> None:
        """A write failed (a full disk, say): the partial file goes, nothing else is touched."""
        try:
            self._file.close()
        except OSError:
            pass
        self.path.unlink(missing_ok=True)


def strict(value: Any) -> Any:
    """A JSON-ready copy: non-finite floats become None (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def dumps_strict(summary: dict) -> str:
    """Strict JSON of a summary; each metric that is not finite is null and named in `not_finite`."""
    metrics = summary.get("metrics", {})
    reasons = {"settling_time_s": "never settled within the band", "step_settling_time_s": "never settled within "
               "the band", "overshoot": "no initial error to overshoot (a step reference has step_overshoot_percent)",
               "step_rise_time_s": "never reached 90 % of the step"}
    missing = {k: reasons.get(k, "not finite") for k, v in metrics.items()
               if isinstance(v, float) and not math.isfinite(v)}
    if missing:
        summary = {**summary, "not_finite": missing}
    return json.dumps(strict(summary), indent=2, allow_nan=False) + "\n"


def _write_synced(path: Path, text: str) -> None:
    with open(path, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


@contextmanager
def _no_interrupts() -> Iterator[None]:
    """SIGINT held back during the commit's renames (it is delivered right after)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, ValueError):  # pragma: no cover - not the main thread or no POSIX signals
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def commit(out: Path, partial: Path, summary: dict) -> None:
    """Put a run's rows (the finished partial CSV) and its summary in place as result.csv and metrics.json."""
    out = Path(out)
    pending = out / ".metrics.json.partial"
    _write_synced(pending, dumps_strict(summary))
    with _no_interrupts():
        (out / "metrics.json").unlink(missing_ok=True)  # from here on no stale summary can vouch for new rows
        os.replace(partial, out / "result.csv")
        os.replace(pending, out / "metrics.json")


def write_frame(out: Path, frame: pd.DataFrame, summary: dict) -> None:
    """Commit an in-memory result (the libcosim engine's) the same way."""
    partial = Path(out) / PARTIAL
    stream = CsvStream(partial)
    try:
        stream.write(list(frame.columns), frame.to_numpy(dtype=float))
    finally:
        stream.close()
    commit(out, partial, summary)


def write_csv_atomically(frame: pd.DataFrame, path: Path) -> None:
    """A table written under a temporary name and renamed: a reader sees the old file or the new one."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial")
    frame.to_csv(partial, index=False)
    os.replace(partial, path)
