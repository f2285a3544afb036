"""How cost grows with work: the controller's doStep against the number of neurons and the system order,
one run against the horizon, and a sweep against its number of runs. Prints tables with the fitted
log-log slopes and writes scaling.png.

    python -m benchmarks.bench_scaling [--out scaling.png]
"""
from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hosmc.builder.package import build_controller
from hosmc.config.scenario import load_scenario
from hosmc.fmu_src import make_controller
from hosmc.fmu_src.parameters import default_values
from hosmc.master.slave import Slave
from hosmc.runner import run_scenario
from hosmc.studies.sweep import Sweep, run_sweep

from .common import build_fmus, table

H = 1e-3


def do_step_us(fmu: Path, n: int, params: dict, steps: int = 3000) -> tuple[float, float]:
    """Median doStep in fmpy and median law.step in process (microseconds), interleaved in blocks."""
    values = default_values(n)
    values.update(params)
    law = make_controller(n, values)
    slave = Slave("controller", fmu)
    slave.instantiate(0.0, None, params)
    vrs = [slave.vr(f"x[{i + 1}]") for i in range(n)] + [slave.vr(f"yd[{i + 1}]") for i in range(n + 1)]
    fmi, inproc = [], []
    try:
        for block in range(steps // 500):
            for k in range(block * 500, (block + 1) * 500):
                u = [0.1 * math.cos(3 * k * H)] + [0.0] * (2 * n)
                slave.set_real(vrs, u)
                start = time.perf_counter()
                slave.step(k * H, H)
                fmi.append(time.perf_counter() - start)
            for k in range(block * 500, (block + 1) * 500):
                u = [0.1 * math.cos(3 * k * H)] + [0.0] * (2 * n)
                start = time.perf_counter()
                law.step(u[:n], u[n:], H)
                inproc.append(time.perf_counter() - start)
    finally:
        slave.close()
    return statistics.median(fmi) * 1e6, statistics.median(inproc) * 1e6


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="scaling.png")
    args = parser.parse_args()
    fmu_dir = build_fmus()
    fmu = fmu_dir / "ArbfnnHosmc.fmu"

    layouts = [(5, {"rbf_inputs": 1, "rbf_per_dim": 5}), (25, {"rbf_per_dim": 5}), (100, {"rbf_per_dim": 10}),
               (400, {"rbf_per_dim": 20})]
    neurons = [(m, *do_step_us(fmu, 2, p)) for m, p in layouts]
    print("controller doStep against the number of neurons (n = 2, r = 2)")
    print(table(["neurons", "fmpy doStep us", "in-process us"], [list(r) for r in neurons]))
    print(f"log-log slope: {slope([r[0] for r in neurons], [r[1] for r in neurons]):.2f}\n")

    orders = []
    for n in (1, 2, 3, 4):
        fmu_n = build_controller(fmu_dir / f"n{n}", n)
        params = {"nominal_model": 0, "g_0": 1.0, **({"rbf_inputs": 1, "rbf_per_dim": 25} if n == 1 else {})}
        orders.append((n, *do_step_us(fmu_n, n, params)))
    print("controller doStep against the system order n (25 neurons)")
    print(table(["n", "fmpy doStep us", "in-process us"], [list(r) for r in orders]))
    print(f"log-log slope: {slope([r[0] for r in orders], [r[1] for r in orders]):.2f}\n")

    base = load_scenario("T1_arbfnn")
    horizons = []
    for horizon in (1.0, 2.0, 5.0, 10.0):
        scenario = replace(base, run=replace(base.run, horizon_s=horizon))
        run_scenario(scenario, fmu_dir)
        start = time.perf_counter()
        run_scenario(scenario, fmu_dir)
        horizons.append((horizon, time.perf_counter() - start))
    print("one T1 run against its horizon (1 ms step)")
    print(table(["horizon s", "wall s"], [list(r) for r in horizons]))
    print(f"log-log slope: {slope(*zip(*horizons)):.2f}\n")

    short = Path(__file__).resolve().parent.parent / "tests" / "sweeps" / "short_arbfnn.toml"
    sweeps = []
    for count in (4, 8, 16, 32):
        sweep = Sweep(str(short), str(short), 1, count, {}, {"plant.pole_mass_kg": {"uniform": [0.2, 0.3]}})
        start = time.perf_counter()
        run_sweep(sweep, fmu_dir, workers=2, progress=False)
        sweeps.append((count, time.perf_counter() - start))
    print("a sweep of 0.5 s runs on 2 local workers against its number of runs (cluster start-up included)")
    print(table(["runs", "wall s"], [list(r) for r in sweeps]))
    print(f"log-log slope: {slope(*zip(*sweeps)):.2f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    for ax, data, xlabel, ylabel in (
            (axes[0, 0], neurons, "neurons", "doStep (us)"), (axes[0, 1], orders, "system order n", "doStep (us)"),
            (axes[1, 0], horizons, "horizon (s)", "wall time (s)"), (axes[1, 1], sweeps, "runs", "wall time (s)")):
        x = [r[0] for r in data]
        ax.loglog(x, [r[1] for r in data], "o-", label="fmpy" if len(data[0]) == 3 else "measured")
        if len(data[0]) == 3:
            ax.loglog(x, [r[2] for r in data], "s--", label="in process")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
