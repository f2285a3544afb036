"""What both sides of a rig share: the rig file resolved to its FMUs and checked, the incoming frames sorted
(fresh, lost, repeated, late, wrong-sized, non-finite), the signals that stop a loop cleanly, the summary."""
from __future__ import annotations

import dataclasses
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from hosmc.config.catalog import BUILTIN_FMUS
from hosmc.config.checks import scenario_problems, with_item_values
from hosmc.errors import ScenarioError
from hosmc.master.execution import whole_steps
from hosmc.master.slave import named_variables, open_slave
from hosmc.rig.config import Rig, check_variables, load_rig
from hosmc.rig.frames import Layout, SequenceTracker
from hosmc.rig.instance import RigInstance
from hosmc.rig.timing import Clock, pin
from hosmc.rig.udp import Link
from hosmc.runner import extracted, fmu_paths

COUNTERS = ("received", "fresh", "lost", "duplicate", "out_of_order", "wrong_size", "non_finite", "superseded")


def open_rig(path: str | Path, fmu_dir: Path | None, implementation: str) -> tuple[Rig, dict[str, Path]]:
    """The rig file checked, its built-in FMUs as `implementation` ("native" or "python"), every value field
    checked against them."""
    rig = load_rig(path)
    scenario = rig.scenario
    fmus = tuple(dataclasses.replace(f, implementation=implementation) if f.fmu in BUILTIN_FMUS else f
                 for f in scenario.fmus)
    scenario = dataclasses.replace(scenario, fmus=fmus)
    rig = dataclasses.replace(rig, scenario=scenario)
    paths = fmu_paths(scenario, fmu_dir)
    slaves = {f.name: open_slave(f.name, paths[f.name], extracted(paths[f.name])) for f in scenario.fmus}
    try:
        scenario = with_item_values(scenario, {name: s.variables for name, s in slaves.items()})
    except ScenarioError as err:
        raise scenario.refusal(err) from None
    problems = scenario_problems(scenario, slaves, paths)
    if problems:
        raise ScenarioError(rig.path, "scenario", str(scenario.refusal(problems[0])))
    rig = dataclasses.replace(rig, scenario=scenario)
    variables = {name: named_variables(paths[name]) for name in (rig.controller, rig.bench)}
    controller_spec = scenario.fmu(rig.controller)
    check_variables(rig, variables, implementation if controller_spec.fmu in BUILTIN_FMUS else "native")
    return rig, paths


def make_side(rig: Rig, paths: dict[str, Path], role: str) -> tuple[RigInstance, Link, Layout, Layout]:
    """This side's FMU instance (not yet started) and link: (instance, link, incoming layout, outgoing layout)."""
    if role == "controller":
        name, incoming, outgoing = rig.controller, rig.measurement, rig.control
        local, remote, key, label = rig.controller_address, rig.bench_address, "transport.controller", "the bench"
    else:
        name, incoming, outgoing = rig.bench, rig.control, rig.measurement
        local, remote, key, label = rig.bench_address, rig.controller_address, "transport.bench", "the controller"
    instance = RigInstance(rig.scenario, name, paths[name], [f.target.partition(".")[2] for f in incoming.values])
    link = Link(local, remote, rig.path, key, label)
    print(f"{role} of {rig.name}: {name} ({paths[name].name}), {local[0]}:{local[1]} <-> {remote[0]}:{remote[1]}",
          file=sys.stderr)
    return instance, link, incoming, outgoing


class Inbox:
    """Sorts incoming datagrams by the layout and the sequence counter; keeps the counts."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self.tracker = SequenceTracker(layout.sequence_bits)
        self.counts = dict.fromkeys(COUNTERS, 0)

    def newest(self, datagrams: list[bytes]):
        """The newest fresh frame among `datagrams` (sequence, echo, timestamp, values), or None; the rest
        counted."""
        best = None
        counts = self.counts
        for data in datagrams:
            counts["received"] += 1
            frame = self.layout.unpack(data)
            if frame is None:
                counts["wrong_size"] += 1
                continue
            kind, number = self.tracker.classify(frame[0])
            if kind != "new":
                counts[kind] += 1
                continue
            if not frame[4]:
                counts["non_finite"] += 1
                continue
            if best is not None:
                counts["superseded"] += 1
            best = (number, frame[1], frame[2], frame[3])
        if best is not None:
            counts["fresh"] += 1
        return best

    def summary(self) -> dict:
        return {**self.counts, "lost": self.tracker.lost, "first_seq": self.tracker.first,
                "newest_seq": self.tracker.newest}


class Stop:
    """SIGINT and SIGTERM, taken at the next period: the loop sends its safe output and commits its results."""

    def __init__(self):
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None


@contextmanager
def stop_on_signals():
    stop = Stop()

    def on_signal(signum, frame):
        stop.signum = signum

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            previous[s] = signal.signal(s, on_signal)
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


EXIT_OVERRUNS = 4  # as `hosmc run --real-time --max-overruns`


@dataclass
class Side:
    """One side's parts, ready for its loop: the steps to run, the FMU instance and the link, both layouts,
    the inbox, the clock, the OS's refusals of --cpu / --rt-priority, and where the outgoing values come from."""

    role: str
    steps: int
    instance: RigInstance
    link: Link
    incoming: Layout
    outgoing: Layout
    inbox: Inbox
    clock: Clock
    notes: list[str]
    sources: list[int]  # the instance's output index of each outgoing value field

    def summary(self, rig: Rig, paths: dict[str, Path], stopped: str, steps: int, lockstep: bool, frames: dict,
                timing: dict, **more) -> dict:
        """metrics.json: what every side reports, and `more`."""
        name = rig.controller if self.role == "controller" else rig.bench
        return {"rig": rig.name, "role": self.role, "completed": stopped == "completed", "stopped": stopped,
                "steps": steps, "period_s": rig.period_s, "lockstep": lockstep, "fmu": str(paths[name]),
                "frames": {**self.inbox.summary(), **frames, "refused_sends": self.link.refused}, **more,
                "timing": {**timing, "wait": "busy" if self.clock.busy else "sleep", "notes": self.notes}}


def prepare(rig: Rig, paths: dict[str, Path], role: str, duration_s: float | None, busy: bool | None,
            cpu: int | None, rt_priority: int | None) -> Side:
    """Everything a side's loop needs before its first frame (the link bound: a port in use is refused here)."""
    duration = duration_s or rig.duration_s
    steps = whole_steps(duration, rig.period_s)
    if steps is None:
        raise ValueError(f"the duration {duration} s is not a whole number of periods of {rig.period_s} s")
    instance, link, incoming, outgoing = make_side(rig, paths, role)
    notes = pin(cpu, rt_priority)
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    sources = [instance.output(f.source.partition(".")[2]) for f in outgoing.values]
    return Side(role, steps, instance, link, incoming, outgoing, Inbox(incoming),
                Clock(rig.period_s, rig.wait == "busy" if busy is None else busy), notes, sources)


def finish(record, summary: dict, stop: Stop, failed: bool) -> int:
    """Commit the results; say why the run stopped early; the exit status (0, 1 failed, 4 overruns, 128 +
    signal)."""
    record.commit(summary)
    stopped = summary["stopped"]
    if stopped != "completed":
        print(f"{'stopped' if not failed else 'failed'}: {stopped}", file=sys.stderr)
    if stop:
        return 128 + int(stop.signum)
    if stopped.endswith("allowed"):
        return EXIT_OVERRUNS
    return 1 if failed else 0


def now_s() -> float:
    """The timestamp a frame carries: CLOCK_MONOTONIC, which both sides on one machine share."""
    return time.monotonic()
