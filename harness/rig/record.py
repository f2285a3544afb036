"""What a rig side writes as it runs: result.csv (the FMU's rows, as `hosmc run` writes them) and trace.csv (each
period's timing and frame bookkeeping), both streamed so that a kill loses at most a second, and metrics.json
at the end, committed with result.csv as `hosmc run` commits its results."""
from __future__ import annotations

import os
import time
from pathlib import Path

from hosmc.results import PARTIAL, commit


class RowWriter:
    """Rows appended as CSV text (floats as Python writes them: the shortest text that reads back the same
    number, as pandas writes them), flushed to the OS about once a second; never a pandas call in the loop."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = Path(path)
        self.file = open(self.path, "w", buffering=1 << 16)
        self.file.write(",".join(columns) + "\n")
        self.rows = 0
        self._flushed = time.monotonic()

    def write(self, row) -> None:
        self.file.write(",".join([repr(float(v)) for v in row]) + "\n")
        self.rows += 1
        if self.rows & 255 == 0 and time.monotonic() - self._flushed > 1.0:
            self.file.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if not self.file.closed:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()


class RigRecord:
    """result.csv and trace.csv of one side, in `out`; `commit` puts them in place with metrics.json."""

    def __init__(self, out: Path, columns: list[str], trace_columns: list[str]):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.result = RowWriter(self.out / PARTIAL, columns)
        self.trace = RowWriter(self.out / ".trace.csv.partial", trace_columns)

    def commit(self, summary: dict) -> None:
        self.result.close()
        self.trace.close()
        os.replace(self.trace.path, self.out / "trace.csv")
        commit(self.out, self.result.path, summary)
