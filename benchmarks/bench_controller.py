"""The controller's doStep in fmpy against the same law called in process (no FMI).

    python -m benchmarks.bench_controller [--steps 20000] [--neurons 25]

Prints median, p99, p99.9 and max in microseconds for: the law's `step` in process, our master's doStep
(hosmc.master.calls: compiled, straight to the FMU's function), fmpy's public FMU2Slave.doStep, and the ratios.
"""
from __future__ import annotations

import argparse
import math
import time

from fmpy.fmi2 import FMU2Slave

from hosmc.fmu_src import make_controller
from hosmc.fmu_src.parameters import default_values
from hosmc.master.slave import Slave

from .common import build_fmus, percentiles_us, table

H = 1e-3


def inputs(k: int) -> list[float]:
    t = k * H
    return [0.1 * math.cos(3 * t), -0.3 * math.sin(3 * t), 0.05 * math.sin(t), 0.05 * math.cos(t), -0.05 * math.sin(t)]


def measure(steps: int, neurons_per_dim: int, fmu_dir) -> dict[str, dict]:
    params = {"rbf_per_dim": neurons_per_dim}
    values = default_values(2)
    values.update(params)
    law = make_controller(2, values)
    in_process = []
    for k in range(steps):
        u = inputs(k)
        start = time.perf_counter()
        law.step(u[:2], u[2:], H)
        in_process.append(time.perf_counter() - start)

    slave = Slave("controller", fmu_dir / "ArbfnnHosmc.fmu")
    slave.instantiate(0.0, None, params)
    vrs = [slave.vr(n) for n in ("x[1]", "x[2]", "yd[1]", "yd[2]", "yd[3]")]
    ours, public = [], []
    try:
        for k in range(steps):
            slave.set_real(vrs, inputs(k))
            start = time.perf_counter()
            slave.step(k * H, H)
            ours.append(time.perf_counter() - start)
        fmu: FMU2Slave = slave._fmu
        for k in range(steps, 2 * steps):
            slave.set_real(vrs, inputs(k))
            start = time.perf_counter()
            fmu.doStep(k * H, H)
            public.append(time.perf_counter() - start)
    finally:
        slave.close()
    return {"in process (law.step)": percentiles_us(in_process),
            "our master's doStep (hosmc.master.calls)": percentiles_us(ours),
            "fmpy FMU2Slave.doStep": percentiles_us(public)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--neurons", type=int, default=5, help="RBF centres per dimension (5 -> 25 neurons)")
    args = parser.parse_args()
    fmu_dir = build_fmus()
    results = measure(args.steps, args.neurons, fmu_dir)
    base = results["in process (law.step)"]["median"]
    rows = [[name, r["median"], r["p99"], r["p99.9"], r["max"], r["median"] / base] for name, r in results.items()]
    print(f"controller step, ARBFNN r = 2, {args.neurons ** 2} neurons, {args.steps} steps (microseconds)")
    print(table(["call", "median", "p99", "p99.9", "max", "x in-process"], rows))


if __name__ == "__main__":
    main()
