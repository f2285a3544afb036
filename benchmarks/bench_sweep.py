"""Sweep throughput on Dask: runs per minute with 1 and with 2 local worker processes, and the speed-up.

    python -m benchmarks.bench_sweep [--samples 10]

Uses the built-in Monte Carlo sweep (T1, three laws, 10 s runs at 1 ms) with fewer samples.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

from hosmc.studies.sweep import load_sweep, run_sweep

from .common import build_fmus, table


def monte_carlo_study(doc: str, samples: int):
    """(fmu_dir, sweep): fresh FMUs and the built-in Monte Carlo sweep with --samples (default `samples`)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=samples)
    args = parser.parse_args()
    return build_fmus(), replace(load_sweep("montecarlo_uncertainty"), samples=args.samples)


def main() -> None:
    fmu_dir, sweep = monte_carlo_study(__doc__, 10)
    rows, reference = [], None
    for workers in (1, 2):
        start = time.perf_counter()
        frame = run_sweep(sweep, fmu_dir, workers=workers, progress=False)
        wall = time.perf_counter() - start
        identical = reference is None or frame.drop(columns="wall_time_s").equals(reference)
        reference = frame.drop(columns="wall_time_s") if reference is None else reference
        rows.append([workers, len(frame), wall, 60 * len(frame) / wall, identical])
    rows = [r + [rows[0][2] / r[2]] for r in rows]
    print(f"Monte Carlo sweep, {len(reference)} runs of 10 s at 1 ms (cluster start-up included)")
    print(table(["workers", "runs", "wall s", "runs/min", "same results", "speed-up"], rows))


if __name__ == "__main__":
    main()
