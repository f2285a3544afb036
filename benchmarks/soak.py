"""Soak: 1,000,000 controller doSteps in one fmpy instance, with the process's resident memory measured
at the start, every 100,000 steps and at the end (a benchmark, not a test: about half a minute).

    python -m benchmarks.soak [--steps 1000000]
"""
from __future__ import annotations

import argparse
import math
import os
import time

from hosmc.master.slave import Slave

from .common import build_fmus

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--bound-mib", type=float, default=5.0, help="allowed growth after the warm-up")
    args = parser.parse_args()
    fmu_dir = build_fmus()
    slave = Slave("controller", fmu_dir / "ArbfnnHosmc.fmu")
    slave.instantiate(0.0, None, {})
    vrs = [slave.vr(n) for n in ("x[1]", "x[2]", "yd[1]", "yd[2]", "yd[3]")]
    h = 1e-3
    try:
        def step(k):
            t = k * h
            slave.set_real(vrs, [0.1 * math.cos(t), -0.1 * math.sin(t), 0.05 * math.sin(t), 0.05 * math.cos(t),
                                 -0.05 * math.sin(t)])
            slave.step(t, h)
            return slave.read()

        for k in range(10_000):  # warm-up: allocator pools and caches fill
            step(k)
        start_rss, start = rss_mib(), time.perf_counter()
        print(f"{'steps':>9} {'RSS MiB':>8} {'growth MiB':>10} {'us/step':>8}")
        print(f"{0:>9} {start_rss:>8.2f} {0.0:>10.2f}")
        last = start
        for k in range(1, args.steps + 1):
            out = step(10_000 + k)
            if k % 100_000 == 0:
                now = time.perf_counter()
                print(f"{k:>9} {rss_mib():>8.2f} {rss_mib() - start_rss:>10.2f} {(now - last) / 1e5 * 1e6:>8.2f}")
                last = now
        growth = rss_mib() - start_rss
        assert all(math.isfinite(v) for v in out)
    finally:
        slave.close()
    verdict = "within" if growth <= args.bound_mib else "BEYOND"
    print(f"{args.steps} steps in {time.perf_counter() - start:.1f} s; RSS growth {growth:.2f} MiB ({verdict} the "
          f"bound of {args.bound_mib} MiB)")


if __name__ == "__main__":
    main()
