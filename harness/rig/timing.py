"""A fixed-period loop's clock: absolute deadlines (t_0 + k T, so no error accumulates), reached by sleeping or
by spinning, and the OS settings a real-time loop asks for (a core of its own, a real-time priority)."""
from __future__ import annotations

import os
import time

import numpy as np

SPIN_S = 2e-4  # sleeping wakes up late by up to this much: the last part is spun


class Clock:
    """Deadlines t_0 + k period on perf_counter; `wait_until(k)` returns how late it woke, in seconds."""

    def __init__(self, period_s: float, busy: bool = False):
        self.period_s, self.busy = period_s, busy
        self.t0 = time.perf_counter()

    def start(self) -> None:
        self.t0 = time.perf_counter()

    def deadline(self, k: int) -> float:
        return self.t0 + k * self.period_s

    def wait_until(self, k: int) -> float:
        deadline = self.t0 + k * self.period_s
        now = time.perf_counter()
        if not self.busy and deadline - now > SPIN_S:
            time.sleep(deadline - now - SPIN_S)
        while (now := time.perf_counter()) < deadline:
            pass
        return now - deadline


def pin(cpu: int | None, priority: int | None) -> list[str]:
    """Apply --cpu and --rt-priority; one line for each the OS refuses (the loop then runs without it)."""
    notes = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as err:
            notes.append(f"--cpu {cpu} refused by the OS ({err.strerror or err}): running on any core "
                         f"(this machine has {os.cpu_count()} cores, numbered from 0)")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, ValueError) as err:
            notes.append(f"--rt-priority {priority} refused by the OS ({getattr(err, 'strerror', None) or err}): "
                         "running at normal priority (it needs root, CAP_SYS_NICE or an rtprio limit in "
                         "/etc/security/limits.conf; SCHED_FIFO priorities are 1-99)")
    return notes


def percentiles_us(samples_s) -> dict:
    """p50, p99, max (and the count) of durations in seconds, in microseconds."""
    a = np.asarray(samples_s, dtype=float)
    if a.size == 0:
        return {"count": 0}
    return {"count": int(a.size), "p50_us": float(np.percentile(a, 50) * 1e6),
            "p99_us": float(np.percentile(a, 99) * 1e6), "max_us": float(a.max() * 1e6)}
