"""Execution: owns the clock, the slaves, the connections, the observers and the manipulators.

Time is integer: t_k = t_0 + k h. Each step: manipulators are asked (`step_commencing`), the Algorithm
transfers and steps, observers are told (`step_complete`). A failing FMU call or Ctrl-C ends the run;
the rows recorded so far are kept in the RunResult, with the reason it stopped.

A slave (hosmc.master.slave.Slave, or a stand-in for unit tests) offers `instantiate`, `input_sender(vrs)`,
`per_step_calls()` (its step(t, h) and read(), its outputs in the order of `outputs`), `set_value`,
`release` and `close`; the per-step calls are bound once per run, so a step calls them without any lookup.
"""
from __future__ import annotations

import gc
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import pandas as pd

from hosmc.errors import SimulationError
from hosmc.master.member import Member

MAX_STEPS = 10 ** 12  # a horizon of more steps than this is refused, not run for ever


def whole_steps(horizon_s: float, step_size_s: float) -> int | None:
    """The number of steps of step_size_s in horizon_s, or None when it is not a positive whole number (to
    1e-9 of the horizon) of at most MAX_STEPS: the one rule the scenario, the sweeps, the API and the Execution
    apply."""
    ratio = horizon_s / step_size_s if step_size_s else math.inf
    if not math.isfinite(ratio) or abs(ratio) > MAX_STEPS:
        return None
    steps = round(ratio)
    if steps < 1 or abs(steps * step_size_s - horizon_s) > 1e-9 * max(1.0, abs(horizon_s)):
        return None
    return steps


@contextmanager
def frozen_heap(enabled: bool = True):
    """The heap as it is, frozen for the block (gc.freeze): the cyclic collector then scans only what the
    block allocates, not the whole heap again and again as results grow (the gain: docs/internals.md, "Where the speed
    comes from"), and a real-time rig pauses less. A caller's own freeze is left alone; `enabled=False` is
    the benchmarks' ablation."""
    frozen = enabled and gc.get_freeze_count() == 0
    if frozen:
        gc.freeze()
    try:
        yield
    finally:
        if frozen:
            gc.unfreeze()


class Interrupts(list):
    """The Ctrl-Cs of a run (one entry each), and whether the loop is inside a step (the FMUs' calls)."""

    stepping = False


@contextmanager
def interrupts_at_step_boundaries():
    """The first Ctrl-C is noted (the yielded Interrupts fills) and taken at the next step boundary, so that
    no FMU is cut short mid-step. A second one, while a step is still in progress (an FMU that hangs in its
    Python code), abandons that step: KeyboardInterrupt inside it, which the FMU answers with an error, and
    the run ends with what it recorded. Only the main thread can install this."""
    interrupted = Interrupts()

    def on_sigint(signum, frame):
        interrupted.append(signum)
        if len(interrupted) == 1:
            sys.stderr.write("\ninterrupted (Ctrl-C): the run stops after this step; Ctrl-C again abandons the "
                             "step in progress\n")
        elif interrupted.stepping:
            raise KeyboardInterrupt("interrupted twice (Ctrl-C): the step in progress was abandoned")

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield interrupted
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


@dataclass(frozen=True)
class Connection:
    """`source` (`instance.output`) feeds `target` (`instance.input`)."""

    source: str
    target: str


def split_name(qualified: str) -> tuple[str, str]:
    instance, _, variable = qualified.partition(".")
    if not variable:
        raise ValueError(f"{qualified!r} is not of the form instance.variable")
    return instance, variable


@dataclass
class RunResult:
    """What a run produced: the recorded rows, and why it stopped early (None when it completed)."""

    frame: pd.DataFrame
    failure: BaseException | None = None
    stopped_at_s: float | None = None
    wall_time_s: float = 0.0
    steps: int = 0
    step_times_s: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.failure is None

    def to_pandas(self) -> pd.DataFrame:
        return self.frame


class Execution:
    """Owns the clock, the members (one per slave: member.py), the connections, the observers and the
    manipulators. The algorithm owns the stepping order (algorithms.py)."""

    def __init__(self, slaves: Sequence, connections: Sequence[Connection], algorithm, step_size_s: float,
                 start_time_s: float = 0.0, decimation: dict[str, int] | None = None, name: str = "run",
                 record: Sequence[str] | None = None, freeze_gc: bool = True):
        if not step_size_s > 0:
            raise ValueError(f"step_size_s must be positive, got {step_size_s!r}")
        self.name = name
        self.freeze_gc = freeze_gc  # the heap frozen during a run (frozen_heap)
        self.recorder = None  # the observer whose rows become the RunResult's frame (add_recorder)
        self.record = None if record is None else set(record)  # outputs to read besides the connected ones
        self.slaves = list(slaves)
        self.members = [Member(s, (decimation or {}).get(s.name, 1)) for s in self.slaves]
        self.by_name = {m.name: m for m in self.members}
        self.connections = list(connections)
        self.algorithm = algorithm
        self.step_size_s = step_size_s
        self.start_time_s = self.stop_time_s = start_time_s
        self.observers: list = []
        self.manipulators: list = []
        self.time_s = start_time_s
        self.timing = False  # when True, every doStep's wall time is kept per instance (real-time reports)
        self._slot: dict[str, tuple[Member, int]] = {}  # a driven input by its qualified name
        self._offsets_set: list[tuple[Member, int]] = []  # inputs given an offset this step (reset at the next)
        self._wired = False
        self.start_values: dict[str, dict] = {}  # instance: {parameter: value}, set before initialization

    @property
    def step_times_s(self) -> dict[str, list[float]]:
        return {m.name: m.step_times_s for m in self.members}

    # --- wiring ------------------------------------------------------------------------------------
    def add_observer(self, observer) -> None:
        self.observers.append(observer)

    def add_recorder(self, recorder) -> None:
        """An observer whose `to_pandas()` rows become the RunResult's frame (one per execution)."""
        if self.recorder is not None:
            raise ValueError("the execution has a recorder already")
        self.recorder = recorder
        self.add_observer(recorder)

    def add_manipulator(self, manipulator) -> None:
        self.manipulators.append(manipulator)

    def _resolve(self, qualified: str) -> tuple[Member, str]:
        instance, variable = split_name(qualified)
        if instance not in self.by_name:
            raise KeyError(f"{qualified!r}: no instance named {instance!r} (have {sorted(self.by_name)})")
        return self.by_name[instance], variable

    def _drive(self, qualified: str, source: tuple[Member, int] | None = None) -> None:
        member, variable = self._resolve(qualified)
        if not member.slave.is_input(variable):
            raise KeyError(f"{qualified!r} is not an input of {member.name!r}")
        if qualified in self._slot:
            if source is not None:
                _, j = self._slot[qualified]
                if member.sources[j] is not None:
                    raise KeyError(f"{qualified!r} is the target of two connections")
                member.sources[j] = source
            return
        self._slot[qualified] = (member, member.drive(variable, source))

    def wire(self) -> None:
        """Resolve connections and manipulator targets to value references (once; KeyError names the culprit)."""
        if self._wired:
            return
        self._wired = True
        if self.record is not None:  # read only what connections and the recorder need
            needed: dict[str, set[str]] = {m.name: set() for m in self.members}
            for qualified in [c.source for c in self.connections] + sorted(self.record):
                member, variable = self._resolve(qualified)
                needed[member.name].add(variable)
            for member in self.members:
                member.slave.watch(needed[member.name])
        for c in self.connections:
            member, variable = self._resolve(c.source)
            if variable not in member.slave.outputs:
                raise KeyError(f"{c.source!r} is not an output of {member.name!r}")
            self._drive(c.target, (member, member.slave.outputs.index(variable)))
        for m in self.manipulators:
            for target in m.targets:
                self._drive(target)

    # --- what manipulators call ----------------------------------------------------------------------
    def set_input(self, qualified: str, value: float) -> None:
        member, j = self._slot[qualified]
        member.base[j] = value

    def add_input(self, qualified: str, value: float) -> None:
        if value:  # adding zero changes nothing (and a disturbance is zero most of the time)
            member, j = self._slot[qualified]
            member.offset[j] += value
            self._offsets_set.append((member, j))

    def set_parameter(self, qualified: str, value) -> None:
        member, variable = self._resolve(qualified)
        member.slave.set_value(variable, value)

    # --- what algorithms ask -------------------------------------------------------------------------
    def ordered(self, order: Sequence[str] | None) -> list[Member]:
        """The members in the given order of instance names (all, in scenario order, when None)."""
        return [self.by_name[name] for name in order] if order else list(self.members)

    # --- what observers read -------------------------------------------------------------------------
    def output_columns(self) -> list[str]:
        return [f"{s.name}.{o}" for s in self.slaves for o in s.outputs]

    def input_columns(self) -> list[str]:
        return [f"{m.name}.{name}" for m in self.members for name in m.inputs]

    def snapshot(self) -> tuple[tuple, tuple]:
        """The latest outputs and applied inputs, per slave: tuples, so a recorder may keep them as they are
        (cheaper than copying every value at every step; and the collector soon stops scanning them)."""
        return tuple([m.outputs for m in self.members]), tuple([m.applied for m in self.members])

    # --- running -------------------------------------------------------------------------------------
    def run(self, stop_time_s: float, parameters: dict[str, dict] | None = None, keep_instances: bool = False
            ) -> RunResult:
        """Initialise every slave with its start values (`parameters`, else `start_values`), step to
        stop_time_s, always close the slaves (or, with keep_instances, terminate them and keep them for
        another run)."""
        steps = whole_steps(stop_time_s - self.start_time_s, self.step_size_s)
        if steps is None:
            raise ValueError(f"the horizon {stop_time_s - self.start_time_s!r} s is not a whole number of steps "
                             f"of {self.step_size_s!r} s")
        self.stop_time_s = stop_time_s
        recorder = self.recorder
        failure, stopped_at, self.steps_done = None, None, 0
        start = time.perf_counter()
        with frozen_heap(self.freeze_gc), interrupts_at_step_boundaries() as interrupted:
            try:
                self._begin(stop_time_s, self.start_values if parameters is None else parameters)
                self._loop(steps, interrupted)
            except (SimulationError, KeyboardInterrupt) as err:
                failure, stopped_at = err, self.time_s
                if len(interrupted) > 1 and not isinstance(err, KeyboardInterrupt):  # the FMU's answer to it
                    failure = KeyboardInterrupt(f"interrupted twice (Ctrl-C) at t = {self.time_s:.6g} s: the step "
                                                f"in progress was abandoned ({err})")
            finally:
                for slave in self.slaves:
                    slave.release() if keep_instances else slave.close()
        frame = recorder.to_pandas() if recorder is not None else pd.DataFrame()
        return RunResult(frame, failure, stopped_at, time.perf_counter() - start, self.steps_done,
                         {k: list(v) for k, v in self.step_times_s.items()})

    def _begin(self, stop_time_s: float, parameters: dict[str, dict]) -> None:
        """Wire (once), instantiate and initialise the slaves, bind the per-step calls, tell everyone."""
        self.wire()
        for slave in self.slaves:
            self.time_s = self.start_time_s
            slave.instantiate(self.start_time_s, stop_time_s, parameters.get(slave.name, {}))
        self._offsets_set.clear()
        for member in self.members:
            member.timing = self.timing
            member.begin(self.step_size_s)
        for hook in [m.simulation_initialized for m in self.manipulators] + \
                [o.simulation_initialized for o in self.observers]:
            hook(self, self.start_time_s)  # manipulators may keep per-run state (a seed, a one-off change)
        self.algorithm.start(self)

    def _loop(self, steps: int, interrupted: Interrupts) -> None:
        """The steps; everything the loop touches is bound to a local first (it runs 10^4 times a second)."""
        t0, h, offsets_set = self.start_time_s, self.step_size_s, self._offsets_set
        commencing = [m.step_commencing for m in self.manipulators]
        completed = [o.step_complete for o in self.observers]
        algorithm_step = self.algorithm.step
        for k in range(steps):
            self.time_s = t = t0 + k * h
            if interrupted:
                raise KeyboardInterrupt(f"interrupted (Ctrl-C) at t = {t:.6g} s")
            if offsets_set:
                for member, j in offsets_set:
                    member.offset[j] = 0.0
                offsets_set.clear()
            for step_commencing in commencing:
                step_commencing(self, t)
            interrupted.stepping = True
            algorithm_step(k, t)
            interrupted.stepping = False
            self.steps_done = k + 1
            t_next = t0 + self.steps_done * h
            for step_complete in completed:
                step_complete(self, t_next)
