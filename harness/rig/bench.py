"""`hosmc rig-plant`: a plant FMU served as a UDP test bench, the rig's other side.

Until the first control frame arrives the plant is held at its initial state and its measurement is sent every
period (so either side may start first). Free-running, the bench then steps once per period with the newest
control it received (held when none came: a bench has no fail-safe of its own here). In lockstep it steps once
per control frame that answers its latest measurement, and sends that measurement again when no answer comes.
"""
from __future__ import annotations

import gc
import time
from pathlib import Path

from hosmc.errors import SimulationError
from hosmc.master.execution import frozen_heap
from hosmc.rig.config import Rig
from hosmc.rig.record import RigRecord
from hosmc.rig.side import finish, now_s, prepare, stop_on_signals
from hosmc.rig.timing import percentiles_us

TRACE = ["time", "step", "control_seq", "fresh", "late_us", "round_trip_us", "step_us", "slack_us"]
RESEND_S = 0.02  # lockstep: a measurement not answered in this time is sent again


def run_bench(rig: Rig, paths: dict[str, Path], out: Path, lockstep: bool = False, duration_s: float | None = None,
              busy: bool | None = None, cpu: int | None = None, rt_priority: int | None = None,
              max_overruns: int | None = None) -> int:
    """Serve the bench side; results in `out`; the exit status (0, 1 failed, 4 overruns, 128 + signal)."""
    side = prepare(rig, paths, "bench", duration_s, busy, cpu, rt_priority)
    steps, instance, link, incoming, outgoing, inbox, clock, sources = (
        side.steps, side.instance, side.link, side.incoming, side.outgoing, side.inbox, side.clock, side.sources)
    record = RigRecord(out, ["time"] + instance.columns, TRACE)
    sent_at: dict[int, float] = {}  # measurement sequence -> when it was sent (the round trip, with an echo)
    t0, h = rig.scenario.run.start_time_s, rig.period_s
    late, round_trips, step_cost = [], [], []
    overruns, stopped, failed, k, seq = 0, "completed", False, 0, 0

    last = [b""]

    def measure(again: bool = False) -> None:
        """Send the plant's measurement under the next number (again: the last one, under its own)."""
        nonlocal seq
        if not again:
            last[0], _ = outgoing.pack([instance.outputs[i] for i in sources], seq, 0, now_s())
            sent_at[seq] = time.perf_counter()
            sent_at.pop(seq - 4096, None)
            seq += 1
        link.send(last[0])

    def answers(frame, asked: int) -> bool:
        """Whether a control frame answers measurement `asked`: by its echo field, else its own sequence."""
        if frame is None:
            return False
        number = frame[1] if incoming.echo is not None else frame[0]
        return number % (1 << incoming.sequence_bits) == asked % (1 << incoming.sequence_bits)

    with stop_on_signals() as stop:
        try:
            instance.start(t0)
            record.result.write(instance.row(t0))
            waited = time.perf_counter()
            frame = None
            measure()
            while frame is None and not stop:  # the plant held until the controller answers
                frame = inbox.newest([d for d in [link.wait(RESEND_S if lockstep else rig.period_s)] if d is not None])
                if time.perf_counter() - waited > rig.start_timeout_s:
                    raise TimeoutError(f"no control frame from the controller ({rig.controller_address[0]}:"
                                       f"{rig.controller_address[1]}) in {rig.start_timeout_s:g} s (start_timeout_s)")
                if frame is None:
                    measure(again=lockstep)  # lockstep: the first measurement again; else a new one each period
            clock.start()
            gc.disable()
            with frozen_heap():
                while k < steps and not stop:
                    if lockstep:
                        lateness = 0.0
                        if k > 0:
                            measure()
                        asked = seq - 1
                        asked_at = last_send = time.perf_counter()
                        while not answers(frame, asked) and not stop:
                            data = link.wait(RESEND_S)
                            frame = inbox.newest([data]) if data is not None else None
                            now = time.perf_counter()
                            if not answers(frame, asked):
                                if now - asked_at > rig.lockstep_timeout_s:
                                    raise TimeoutError(f"lockstep: no control frame for step {k} in "
                                                       f"{rig.lockstep_timeout_s:g} s (lockstep_timeout_s)")
                                if now - last_send > RESEND_S:
                                    measure(again=True)
                                    last_send = now
                        if stop:
                            break
                    else:
                        lateness = clock.wait_until(k)
                        if k > 0:
                            frame = inbox.newest(link.drain())
                    woke = time.perf_counter()
                    t = t0 + k * h
                    instance.commence(t)
                    round_trip = 0.0  # the control that answers a measurement, since that measurement left
                    if frame is not None:
                        instance.take_frame(frame[3])
                        if incoming.echo is not None and frame[1] in sent_at:
                            round_trip = woke - sent_at[frame[1]]
                            round_trips.append(round_trip)
                    instance.advance(t, h)
                    stepped = time.perf_counter()
                    if not lockstep:
                        measure()
                    t_next = t0 + (k + 1) * h
                    slack = clock.deadline(k + 1) - time.perf_counter()
                    if not lockstep and slack < 0:
                        overruns += 1
                    late.append(lateness)
                    step_cost.append(stepped - woke)
                    record.result.write(instance.row(t_next))
                    record.trace.write((t_next, k, frame[0] if frame else -1, frame is not None, lateness * 1e6,
                                        round_trip * 1e6, (stepped - woke) * 1e6, slack * 1e6))
                    frame = None
                    k += 1
                    if max_overruns is not None and overruns > max_overruns:
                        stopped = f"{overruns} deadline overruns, more than the {max_overruns} allowed"
                        break
                if lockstep and k == steps:
                    measure()  # the state at the end, as the controller's last frame would ask
        except (SimulationError, TimeoutError) as err:
            stopped, failed = str(err), True
        finally:
            gc.enable()
            link.close()
            instance.close()
        if stop:
            stopped = f"stopped by signal {stop.signum} at step {k}"
    summary = side.summary(rig, paths, stopped, k, lockstep, {},
                           {"overruns": overruns, "wake_late": percentiles_us(late),
                            "round_trip": percentiles_us(round_trips), "step": percentiles_us(step_cost)})
    return finish(record, summary, stop, failed)
