"""`hosmc rig`: the controller FMU against a bench, one control frame per period.

Free-running, the loop wakes at t_0 + k T, takes the newest fresh measurement frame, steps the law over the time
since its last step, and sends the control frame; the fail-safe (failsafe.py) decides when the law is trusted.
In lockstep, each measurement frame is one step: the loop waits for it, so the closed loop over the socket is
the co-simulation `hosmc run` computes, number for number.
"""
from __future__ import annotations

import gc
import math
import time
from pathlib import Path

from hosmc.errors import SimulationError
from hosmc.master.execution import frozen_heap
from hosmc.rig.config import Rig
from hosmc.rig.failsafe import HOLD, RUN, SAFE, FailSafe
from hosmc.rig.record import RigRecord
from hosmc.rig.side import finish, now_s, prepare, stop_on_signals
from hosmc.rig.timing import percentiles_us

TRACE = ["time", "step", "seq", "fresh", "failsafe", "late_us", "receive_us", "step_us", "send_us", "slack_us"]


def run_controller(rig: Rig, paths: dict[str, Path], out: Path, lockstep: bool = False, duration_s: float | None = None,
                   busy: bool | None = None, cpu: int | None = None, rt_priority: int | None = None,
                   max_overruns: int | None = None) -> int:
    """Run the controller side; results in `out`; the exit status (0, 1 failed, 4 overruns, 128 + signal)."""
    side = prepare(rig, paths, "controller", duration_s, busy, cpu, rt_priority)
    steps, instance, link, outgoing, inbox, clock = (side.steps, side.instance, side.link, side.outgoing,
                                                     side.inbox, side.clock)
    fs = rig.failsafe
    failsafe = FailSafe(fs.stale_after, fs.resume_after, fs.safe_value, round(fs.ramp_s / rig.period_s), fs.on_resume)
    sent_columns = [f"sent.{f.source}" for f in outgoing.values]
    record = RigRecord(out, ["time"] + instance.columns, TRACE + sent_columns)
    sources = side.sources
    t0, h = rig.scenario.run.start_time_s, rig.period_s
    counts = {"clipped": 0, "overruns": 0, "lockstep_resent": 0}
    late, loop_cost, step_cost = [], [], []
    stopped, failed = "completed", False
    k = 0
    with stop_on_signals() as stop:
        try:
            instance.start(t0)
            last_sent = [instance.outputs[i] for i in sources]
            record.result.write(instance.row(t0))
            last_end = 0  # the step index the law's time has reached
            last_frame = None
            control = b""
            first = link.wait(rig.start_timeout_s)
            if first is None:
                raise TimeoutError(f"no measurement frame from the bench ({rig.bench_address[0]}:"
                                   f"{rig.bench_address[1]}) in {rig.start_timeout_s:g} s (start_timeout_s)")
            pending = [first]
            clock.start()
            gc.disable()  # no collector pause in the loop: a row is a few floats and strings, no cycles
            with frozen_heap():
                while k < steps and not stop:
                    if lockstep:
                        woke = time.perf_counter()
                        lateness = 0.0
                        frame = inbox.newest(pending or [])
                        while frame is None and not stop:
                            data = link.wait(rig.lockstep_timeout_s)
                            if data is None:
                                raise TimeoutError(f"lockstep: no measurement frame for step {k} in "
                                                   f"{rig.lockstep_timeout_s:g} s (lockstep_timeout_s)")
                            frame = inbox.newest([data])
                            if frame is None and control:  # a repeat: our answer was lost, send it again
                                link.send(control)
                                counts["lockstep_resent"] += 1
                        if stop:
                            break
                        received = time.perf_counter()
                    else:
                        lateness = clock.wait_until(k)
                        woke = time.perf_counter()
                        frame = inbox.newest(pending + link.drain())
                        received = time.perf_counter()
                    pending = []
                    t = t0 + k * h
                    mode = failsafe.tick(frame is not None, t)
                    if frame is not None:
                        last_frame = frame
                    try:
                        instance.commence(t)  # a scenario's parameter change may be refused here
                        if frame is not None:
                            instance.take_frame(frame[3])
                    except SimulationError as err:
                        failsafe.engage(t, f"the FMU refused an input: {err}", fault=True)
                        mode = SAFE
                    if mode == RUN:
                        try:
                            if failsafe.needs_reset:
                                instance.restore()
                                failsafe.needs_reset = False
                            start = t0 + last_end * h
                            instance.advance(start, h if last_end == k else t0 + (k + 1) * h - start)
                            last_end = k + 1
                            values = [instance.outputs[i] for i in sources]
                            bad = next((f.source for f, v in zip(outgoing.values, values) if not math.isfinite(v)),
                                       None)
                            if bad is not None:
                                failsafe.engage(t, f"{bad} is not finite", fault=True)
                                mode = SAFE
                        except SimulationError as err:
                            failsafe.engage(t, f"the FMU refused the step: {err}", fault=True)
                            mode = SAFE
                    if mode == SAFE:
                        values = failsafe.output(last_sent)
                    elif mode == HOLD:
                        values = last_sent
                    stepped = time.perf_counter()
                    control, clipped = outgoing.pack(values, k, last_frame[0] if last_frame else 0, now_s())
                    counts["clipped"] += clipped
                    link.send(control)
                    last_sent = values
                    sent = time.perf_counter()
                    t_next = t0 + (k + 1) * h
                    slack = clock.deadline(k + 1) - sent
                    if not lockstep and slack < 0:
                        counts["overruns"] += 1
                    late.append(lateness)
                    loop_cost.append(sent - woke)
                    step_cost.append(stepped - received)
                    record.result.write(instance.row(t_next))
                    record.trace.write((t_next, k, last_frame[0] if frame else -1, frame is not None,
                                        failsafe.engaged, lateness * 1e6, (received - woke) * 1e6,
                                        (stepped - received) * 1e6, (sent - stepped) * 1e6, slack * 1e6, *values))
                    k += 1
                    if max_overruns is not None and counts["overruns"] > max_overruns:
                        stopped = f"{counts['overruns']} deadline overruns, more than the {max_overruns} allowed"
                        break
        except (SimulationError, TimeoutError) as err:
            stopped, failed = str(err), True
        finally:
            gc.enable()
            safe, _ = outgoing.pack([fs.safe_value] * len(outgoing.values), k, 0, now_s())
            for _ in range(3):  # the last word is always the safe output (a lost datagram is not the last)
                link.send(safe)
            link.close()
            instance.close()
        if stop:
            stopped = f"stopped by signal {stop.signum} at step {k}: the safe output was sent"
    summary = side.summary(rig, paths, stopped, k, lockstep,
                           {"clipped_values": counts["clipped"], "resent": counts["lockstep_resent"]},
                           {"overruns": counts["overruns"], "wake_late": percentiles_us(late),
                            "loop": percentiles_us(loop_cost), "step": percentiles_us(step_cost)},
                           failsafe={"events": failsafe.events, "safe_periods": failsafe.safe_periods,
                                     "stale_after": fs.stale_after, "resume_after": fs.resume_after})
    return finish(record, summary, stop, failed)
