"""Execution: owns the clock, the slaves, the connections, the observers and the manipulators.

Time is integer: t_k = t_0 + k h. Each step: manipulators are asked (`step_commencing`), the Algorithm
transfers and steps, observers are told (`step_complete`). A failing FMU call or Ctrl-C ends the run;
the rows recorded so far are kept in the RunResult, with the reason it stopped.

A slave (hosmc.slave.Slave, or a stand-in for unit tests) offers `instantiate`, `input_sender(vrs)`,
`per_step_calls()` (its step(t, h) and read(), its outputs in the order of `outputs`), `set_value`,
`release` and `close`; the per-step calls are bound once per run, so a step calls them without any lookup.
"""
from __future__ import annotations

import gc
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Sequence

import pandas as pd

from .errors import SimulationError

def whole_steps(horizon_s: float, step_size_s: float) -> int | None:
    """The number of steps of step_size_s in horizon_s, or None when it is not a positive whole number (to
    1e-9 of the horizon): the one rule the scenario, the sweeps, the API and the Execution apply."""
    steps = round(horizon_s / step_size_s)
    if steps < 1 or abs(steps * step_size_s - horizon_s) > 1e-9 * max(1.0, abs(horizon_s)):
        return None
    return steps


@contextmanager
def frozen_heap(enabled: bool = True):
    """The heap as it is, frozen for the block (gc.freeze): the cyclic collector then scans only what the
    block allocates, not the whole heap again and again as results grow. Measured: a sixth of a 10 s run's
    wall time in the benchmark's process, which has libcosim and pandas loaded (README, "Where the speed
    comes from"), and fewer pauses for a real-time rig. A caller's own freeze is left alone; `enabled=False`
    is the benchmarks' ablation."""
    frozen = enabled and gc.get_freeze_count() == 0
    if frozen:
        gc.freeze()
    try:
        yield
    finally:
        if frozen:
            gc.unfreeze()


@contextmanager
def interrupts_at_step_boundaries():
    """Ctrl-C is noted (the yielded list fills) and taken at the next step boundary, never inside an FMU's
    Python code, where pythonfmu would turn it into fmi2Fatal. Only the main thread can install this."""
    interrupted: list[int] = []
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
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
        self.index = {s.name: i for i, s in enumerate(self.slaves)}
        self.connections = list(connections)
        self.algorithm = algorithm
        self.step_size_s = step_size_s
        self.start_time_s = self.stop_time_s = start_time_s
        self.decimation = [int((decimation or {}).get(s.name, 1)) for s in self.slaves]
        self.observers: list = []
        self.manipulators: list = []
        self.time_s = start_time_s
        self.timing = False  # when True, every doStep's wall time is kept per instance (real-time reports)
        self.step_times_s: dict[str, list[float]] = {s.name: [] for s in self.slaves}
        self._inputs: list[list[str]] = [[] for _ in self.slaves]  # driven input names per slave
        self._input_vrs: list[list[int]] = [[] for _ in self.slaves]
        self._sources: list[list[tuple[int, int] | None]] = [[] for _ in self.slaves]
        self._start_values: list[list[float]] = [[] for _ in self.slaves]  # of the driven inputs
        self._base: list[list[float]] = [[] for _ in self.slaves]  # value of unconnected inputs
        self._offset: list[list[float]] = [[] for _ in self.slaves]
        self._applied: list[tuple] = [() for _ in self.slaves]  # tuples: replaced, never changed
        self._slot: dict[str, tuple[int, int]] = {}
        self._outputs: list[tuple] = [() for _ in self.slaves]  # tuples: replaced, never changed
        self._offsets_set: list[tuple[int, int]] = []  # slots given an offset this step (reset at the next)
        self._senders: list = []  # per slave: send(values) for its driven inputs (bound at each run)
        self._steps: list = []  # per slave: its step(t, h) and read(), bound at each run
        self._reads: list = []
        self._step_h: list[float] = []
        self._wired = False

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

    def _resolve(self, qualified: str):
        instance, variable = split_name(qualified)
        if instance not in self.index:
            raise KeyError(f"{qualified!r}: no instance named {instance!r} (have {sorted(self.index)})")
        return self.index[instance], variable

    def _drive(self, qualified: str, source: tuple[int, int] | None = None) -> None:
        si, variable = self._resolve(qualified)
        slave = self.slaves[si]
        if not slave.is_input(variable):
            raise KeyError(f"{qualified!r} is not an input of {slave.name!r}")
        if qualified in self._slot:
            if source is not None:
                _, j = self._slot[qualified]
                if self._sources[si][j] is not None:
                    raise KeyError(f"{qualified!r} is the target of two connections")
                self._sources[si][j] = source
            return
        self._slot[qualified] = (si, len(self._inputs[si]))
        self._inputs[si].append(variable)
        self._input_vrs[si].append(slave.vr(variable))
        self._sources[si].append(source)
        self._start_values[si].append(float(slave.variable(variable).start or 0.0))

    def wire(self) -> None:
        """Resolve connections and manipulator targets to value references (once; KeyError names the culprit)."""
        if self._wired:
            return
        self._wired = True
        if self.record is not None:  # read only what connections and the recorder need
            needed: dict[int, set[str]] = {i: set() for i in range(len(self.slaves))}
            for qualified in [c.source for c in self.connections] + sorted(self.record):
                si, variable = self._resolve(qualified)
                needed[si].add(variable)
            for si, slave in enumerate(self.slaves):
                slave.watch(needed[si])
        for c in self.connections:
            si, variable = self._resolve(c.source)
            slave = self.slaves[si]
            if variable not in slave.outputs:
                raise KeyError(f"{c.source!r} is not an output of {slave.name!r}")
            self._drive(c.target, (si, slave.outputs.index(variable)))
        for m in self.manipulators:
            for target in m.targets:
                self._drive(target)

    # --- what manipulators call ----------------------------------------------------------------------
    def set_input(self, qualified: str, value: float) -> None:
        si, j = self._slot[qualified]
        self._base[si][j] = value

    def add_input(self, qualified: str, value: float) -> None:
        if value:  # adding zero changes nothing (and a disturbance is zero most of the time)
            si, j = self._slot[qualified]
            self._offset[si][j] += value
            self._offsets_set.append((si, j))

    def set_parameter(self, qualified: str, value) -> None:
        si, variable = self._resolve(qualified)
        self.slaves[si].set_value(variable, value)

    # --- what algorithms call ------------------------------------------------------------------------
    def step_order(self, order: Sequence[str] | None) -> list[int]:
        return [self.index[name] for name in order] if order else list(range(len(self.slaves)))

    def transfer(self, si: int) -> None:
        """Hand slave si its inputs: connected ones from the latest outputs, plus every offset."""
        outputs = self._outputs
        self._applied[si] = values = tuple([(outputs[source[0]][source[1]] if source is not None else base) + offset
                                            for source, base, offset in zip(self._sources[si], self._base[si],
                                                                            self._offset[si])])
        self._senders[si](values)

    def advance(self, si: int, t: float) -> None:
        if self.timing:
            start = time.perf_counter()
            self._steps[si](t, self._step_h[si])
            self.step_times_s[self.slaves[si].name].append(time.perf_counter() - start)
        else:
            self._steps[si](t, self._step_h[si])

    def refresh(self, si: int) -> None:
        self._outputs[si] = self._reads[si]()

    # --- what observers read -------------------------------------------------------------------------
    def output_columns(self) -> list[str]:
        return [f"{s.name}.{o}" for s in self.slaves for o in s.outputs]

    def input_columns(self) -> list[str]:
        return [f"{s.name}.{name}" for s, names in zip(self.slaves, self._inputs) for name in names]

    def snapshot(self) -> tuple[tuple, tuple]:
        """The latest outputs and applied inputs, per slave: tuples, so a recorder may keep them as they are
        (cheaper than copying every value at every step; and the collector soon stops scanning them)."""
        return tuple(self._outputs), tuple(self._applied)

    # --- running -------------------------------------------------------------------------------------
    def run(self, stop_time_s: float, parameters: dict[str, dict] | None = None, keep_instances: bool = False
            ) -> RunResult:
        """Initialise every slave with its parameters, step to stop_time_s, always close the slaves (or,
        with keep_instances, terminate them and keep them for another run)."""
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
                self._begin(stop_time_s, parameters or {})
                self._loop(steps, interrupted)
            except (SimulationError, KeyboardInterrupt) as err:
                failure, stopped_at = err, self.time_s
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
        self._base = [list(values) for values in self._start_values]  # each run starts afresh
        self._applied = [tuple(values) for values in self._start_values]
        self._offset = [[0.0] * len(values) for values in self._start_values]
        self._offsets_set.clear()
        self._senders = [slave.input_sender(vrs) for slave, vrs in zip(self.slaves, self._input_vrs)]
        bound = [slave.per_step_calls() for slave in self.slaves]
        self._steps, self._reads = [step for step, _ in bound], [read for _, read in bound]
        self._step_h = [self.step_size_s * d for d in self.decimation]
        for si in range(len(self.slaves)):
            self.refresh(si)
        for hook in [m.simulation_initialized for m in self.manipulators] + \
                [o.simulation_initialized for o in self.observers]:
            hook(self, self.start_time_s)  # manipulators may keep per-run state (a seed, a one-off change)
        self.algorithm.start(self)

    def _loop(self, steps: int, interrupted: list) -> None:
        """The steps; everything the loop touches is bound to a local first (it runs 10^4 times a second)."""
        t0, h, offsets_set, offset = self.start_time_s, self.step_size_s, self._offsets_set, self._offset
        commencing = [m.step_commencing for m in self.manipulators]
        completed = [o.step_complete for o in self.observers]
        algorithm_step = self.algorithm.step
        for k in range(steps):
            self.time_s = t = t0 + k * h
            if interrupted:
                raise KeyboardInterrupt(f"interrupted (Ctrl-C) at t = {t:.6g} s")
            if offsets_set:
                for si, j in offsets_set:
                    offset[si][j] = 0.0
                offsets_set.clear()
            for step_commencing in commencing:
                step_commencing(self, t)
            algorithm_step(self, k, t)
            self.steps_done = k + 1
            t_next = t0 + self.steps_done * h
            for step_complete in completed:
                step_complete(self, t_next)
