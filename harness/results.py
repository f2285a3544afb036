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
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from hosmc.studies.metrics import REFERENCE_COLUMN

if TYPE_CHECKING:  # the runner imports nothing of this module at its top; this one takes the runner lazily
    from hosmc.master.execution import RunResult
    from hosmc.runner import PreparedRun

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


# --- a run committed to its folder: the one code path of `hosmc run` and `hosmc.run` ----------------------
def column_units(prepared: PreparedRun) -> dict[str, str]:
    """The unit of every result column, from the FMUs' model descriptions ("" where they declare none)."""
    execution = prepared.execution
    units = {"time": "s"}
    for column in execution.output_columns() + execution.input_columns():
        inst, _, name = column.partition(".")
        slave = execution.by_name[inst].slave
        units[column] = getattr(slave.variables.get(name), "unit", None) or ""
    units.update({column: "" for column in prepared.recorder.signals})
    if prepared.scenario.reference is not None:  # the reference is in the unit of the output it is for
        units[REFERENCE_COLUMN] = units.get(prepared.scenario.metrics.output, "")
    return units


def real_time_report(pacer, result: RunResult) -> dict:
    """Overruns and the doStep latency percentiles (microseconds) of every instance."""
    import numpy as np

    def percentiles(samples):
        if not samples:
            return {}
        us = np.asarray(samples) * 1e6
        return {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)),
                "p99.9": float(np.percentile(us, 99.9)), "max": float(us.max())}

    per_instance = {name: percentiles(times) for name, times in result.step_times_s.items()}
    return {"factor": pacer.factor, "overruns": pacer.overruns,
            "max_lateness_us": max(pacer.lateness_s, default=0.0) * 1e6,
            "do_step_us": per_instance.get("controller", next(iter(per_instance.values()), {})),
            "do_step_us_per_instance": per_instance}


def metrics_columns(m) -> dict:
    """What metrics.json says of the metrics' columns (what `hosmc metrics FILE` reads back)."""
    return {"output": m.output, "control": m.control, "settle_band": m.settle_band,
            **({"step": list(m.step)} if m.step is not None else {})}


def columns_beside(path: Path) -> dict | None:
    """The metrics' columns that the metrics.json beside a result file names, or None (none there, or none
    named)."""
    summary = Path(path).with_name("metrics.json")
    try:
        columns = json.loads(summary.read_text(encoding="utf-8")).get("metrics_columns")
    except (OSError, ValueError, AttributeError):
        return None
    return columns if isinstance(columns, dict) else None


def scoring_columns(known: dict | None, output: str | None = None, control: str | None = None,
                    settle_band: float | None = None) -> dict | None:
    """How a result is scored: what is known of it (metrics_columns of its scenario, of its metrics.json or
    of its frame) with the given overrides, as keyword arguments of compute_metrics / metrics_from_csv
    (output, control, settle_band, step); None while the output or the control is unknown."""
    chosen = dict(known or {})
    chosen.update({k: v for k, v in (("output", output), ("control", control), ("settle_band", settle_band))
                   if v is not None})
    if not chosen.get("output") or not chosen.get("control"):
        return None
    return {"output": chosen["output"], "control": chosen["control"],
            "settle_band": chosen.get("settle_band", 0.02),
            "step": tuple(chosen["step"]) if chosen.get("step") else None}


@dataclass
class WrittenRun:
    """A run committed to its folder: result.csv and metrics.json (`summary`), and what the run returned."""

    out: Path
    summary: dict
    rows: int
    result: RunResult


def write_run(prepared: PreparedRun, out: Path, fmu_dir: Path | None = None, engine: str = "fmpy",
              pacer=None) -> WrittenRun:
    """Run a prepared scenario into `out`: rows streamed to disk as they are made, the metrics and the fall
    verdict computed as they stream by (nothing read back), then result.csv and metrics.json committed
    together (results.commit). A run that stops midway is committed too, with its error. OSError when the
    results cannot be written (the partial file removed, earlier results kept). `engine="libcosim"` runs the
    exported SSP in libcosim instead (the checks of `prepare_run` done all the same)."""
    from hosmc.master.execution import RunResult
    from hosmc.runner import run_prepared
    from hosmc.studies.metrics import FlagTap, MetricsTap, scored

    scenario, m = prepared.scenario, prepared.scenario.metrics
    out = Path(out)
    metrics, flags, sink = MetricsTap.of(m), FlagTap(), None
    try:
        if engine == "libcosim":
            from hosmc.interop.libcosim import run_libcosim

            frame = run_libcosim(scenario, fmu_dir)
            result = RunResult(frame, steps=len(frame) - 1)
            rows = len(frame)
        else:
            sink = CsvStream(out / PARTIAL)
            prepared.stream_to(sink, taps=(metrics, flags))
            result = run_prepared(prepared)
            sink.close()
            rows = sink.rows
        summary = {"scenario": scenario.name, "completed": result.completed, "steps": result.steps,
                   "step_size_s": scenario.run.step_size_s, "horizon_s": scenario.run.horizon_s,
                   "wall_time_s": result.wall_time_s, "metrics": {},
                   "metrics_columns": metrics_columns(m)}
        if not result.completed:
            summary["error"] = str(result.failure) or type(result.failure).__name__
            summary["stopped_at_s"] = result.stopped_at_s
        try:
            if sink is None:
                summary["metrics"] = scored(result.frame, m) if rows > 1 else {}
            else:
                summary["metrics"] = metrics.result()
        except KeyError as err:
            summary.update(completed=False, error=f"the metrics could not be computed: {err}")
        if sink is not None:
            summary["units"] = column_units(prepared)
        if flags.raised is not None:
            summary["verdict"] = {"fell": True, "signal": flags.raised[0], "at_s": flags.raised[1]}
        if pacer is not None and engine == "fmpy":
            summary["real_time"] = real_time_report(pacer, result)
        if sink is None:
            write_frame(out, result.frame, summary)
        else:
            commit(out, out / PARTIAL, summary)
    except OSError:
        if sink is not None:
            sink.abandon()
        raise
    return WrittenRun(out, summary, rows, result)
