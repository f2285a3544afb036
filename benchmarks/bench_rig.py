"""The rig's timing on this machine: `hosmc rig` against `hosmc rig-plant` over loopback at 1 kHz, free-running,
with the native FMUs; wake-up jitter (p50/p99/max), overruns per 10,000 steps and the loop's own cost per step
(receive, doStep, send, record), sleeping against spinning, pinned to a core against not; and lockstep's
round trips per second.

    python -m benchmarks.bench_rig [--duration 10] [--python]

Each configuration is a fresh pair of processes; the controller is pinned to the last core, the bench to the
first, when pinned. Figures come from each side's metrics.json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .common import table


def pair(rig: str, out: Path, options: list[str], controller_options=(), bench_options=()) -> tuple[dict, dict, float]:
    cmd = [sys.executable, "-m", "hosmc"]
    bench = subprocess.Popen(cmd + ["rig-plant", rig, "--out", str(out / "bench"), *options, *bench_options],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    start = time.perf_counter()
    controller = subprocess.run(cmd + ["rig", rig, "--out", str(out / "controller"), *options, *controller_options],
                                capture_output=True, text=True)
    wall = time.perf_counter() - start
    bench.wait(120)
    if controller.returncode or bench.returncode:
        raise SystemExit(f"{options}: controller {controller.returncode}, bench {bench.returncode}: "
                         f"{controller.stderr[-1000:]} {bench.stderr.read()[-1000:]}")
    read = lambda side: json.loads((out / side / "metrics.json").read_text())
    return read("controller"), read("bench"), wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0, help="seconds per configuration (default 10)")
    p.add_argument("--python", action="store_true", help="the Python FMUs instead of the native ones")
    args = p.parse_args(argv)
    last = str((os.cpu_count() or 1) - 1)
    build = ["--python"] if args.python else []
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for wait in ("sleep", "busy"):
            for pinned in (False, True):
                options = ["--duration", str(args.duration), *build] + (["--busy-wait"] if wait == "busy" else [])
                c, b, _ = pair("cartpole_udp", Path(tmp) / f"{wait}{pinned}", options,
                               ["--cpu", last] if pinned else [], ["--cpu", "0"] if pinned else [])
                ct, bt = c["timing"], b["timing"]
                per_10k = 1e4 / max(c["steps"], 1)
                rows.append([wait, "yes" if pinned else "no", ct["wake_late"]["p50_us"], ct["wake_late"]["p99_us"],
                             ct["wake_late"]["max_us"], round(ct["overruns"] * per_10k, 1),
                             round(bt["overruns"] * per_10k, 1), ct["loop"]["p50_us"], ct["loop"]["p99_us"],
                             bt["round_trip"]["p50_us"], bt["round_trip"]["p99_us"],
                             c["frames"]["fresh"] * per_10k])
        c, _, wall = pair("cartpole_udp", Path(tmp) / "lockstep", ["--duration", str(args.duration), "--lockstep",
                                                                   *build])
    print(f"hosmc rig cartpole_udp against hosmc rig-plant, 1 kHz over loopback, {args.duration:g} s each, "
          f"{'Python' if args.python else 'native'} FMUs, {os.cpu_count()} cores")
    print(table(["wait", "pinned", "late p50 us", "late p99 us", "late max us", "overruns/10k (ctl)",
                 "overruns/10k (bench)", "loop p50 us", "loop p99 us", "round trip p50 us", "round trip p99 us",
                 "fresh/10k"], rows))
    print(f"lockstep: {c['steps']} steps in {c['timing']['loop']['count']} round trips, the controller process "
          f"{wall:.2f} s in all (start-up included): {c['steps'] / wall:.0f} steps/s; loop p50 "
          f"{c['timing']['loop']['p50_us']:.1f} us (the wait for the bench's frame included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
