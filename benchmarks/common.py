"""Shared helpers of the benchmark scripts: percentiles, a fresh FMU build, a table printer."""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from hosmc.builder.package import build_all


def build_fmus(n: int = 2) -> Path:
    out = Path(tempfile.mkdtemp(prefix="hosmc_bench_"))
    build_all(out, n)
    return out


def percentiles_us(samples_s: list[float]) -> dict[str, float]:
    ordered = sorted(samples_s)

    def at(q: float) -> float:
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1e6

    return {"median": statistics.median(ordered) * 1e6, "p99": at(0.99), "p99.9": at(0.999),
            "max": ordered[-1] * 1e6}


def timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def table(headers: list[str], rows: list[list]) -> str:
    cells = [[f"{c:.4g}" if isinstance(c, float) else str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths))
    return "\n".join([line, "  ".join("-" * w for w in widths)] +
                     ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells])
