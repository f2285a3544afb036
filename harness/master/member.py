"""One slave as the Execution holds it: its driven inputs, where each comes from, the values it was last
handed, its latest outputs and its bound per-step calls. The algorithms step members; nothing else does."""
from __future__ import annotations

from time import perf_counter


class Member:
    """A slave in an Execution. Inputs are the ones the master drives (connection targets and manipulator
    targets), in the order they were wired; `outputs` and `applied` are tuples, replaced and never changed,
    so a recorder may keep them as they are."""

    __slots__ = ("slave", "name", "decimation", "inputs", "input_vrs", "sources", "start_values", "base",
                 "offset", "applied", "outputs", "send", "step", "read", "step_h", "timing", "step_times_s")

    def __init__(self, slave, decimation: int = 1):
        self.slave, self.name, self.decimation = slave, slave.name, int(decimation)
        self.inputs: list[str] = []  # driven input names
        self.input_vrs: list = []
        self.sources: list = []  # per input: (member, output index) of its connection, or None
        self.start_values: list[float] = []  # of the driven inputs, from the model description
        self.base: list[float] = []  # the value of an unconnected input (manipulators set it)
        self.offset: list[float] = []  # added this step (disturbances, noise)
        self.applied: tuple = ()
        self.outputs: tuple = ()
        self.send = self.step = self.read = None  # bound at each run (begin)
        self.step_h = 0.0
        self.timing = False
        self.step_times_s: list[float] = []

    def drive(self, variable: str, source=None) -> int:
        """Add an input the master drives; its index."""
        self.inputs.append(variable)
        self.input_vrs.append(self.slave.vr(variable))
        self.sources.append(source)
        self.start_values.append(float(self.slave.variable(variable).start or 0.0))
        return len(self.inputs) - 1

    def begin(self, step_size_s: float) -> None:
        """Start a run: input values afresh, the per-step calls of the new instance bound."""
        self.base = list(self.start_values)
        self.applied = tuple(self.start_values)
        self.offset = [0.0] * len(self.start_values)
        self.send = self.slave.input_sender(self.input_vrs)
        self.step, self.read = self.slave.per_step_calls()
        self.step_h = step_size_s * self.decimation
        self.step_times_s = []
        self.refresh()

    # --- what the algorithms call, in this order for each member they step ------------------------------
    def transfer(self) -> None:
        """Hand the slave its inputs: connected ones from their sources' latest outputs, plus every offset."""
        self.applied = values = tuple([(source[0].outputs[source[1]] if source is not None else base) + offset
                                       for source, base, offset in zip(self.sources, self.base, self.offset)])
        self.send(values)

    def advance(self, t: float) -> None:
        if self.timing:
            start = perf_counter()
            self.step(t, self.step_h)
            self.step_times_s.append(perf_counter() - start)
        else:
            self.step(t, self.step_h)

    def refresh(self) -> None:
        self.outputs = self.read()
