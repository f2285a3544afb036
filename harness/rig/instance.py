"""One FMU of a rig and the inputs its loop drives: first the values its incoming frame carries, then the
scenario's events on this instance (the controller's reference and sensor noise, the bench's disturbances),
applied by the master's own manipulators, so that a rig step hands the FMU exactly what a `hosmc run` step does.
"""
from __future__ import annotations

from pathlib import Path

from hosmc.config.checks import reference_width
from hosmc.config.scenario import Scenario
from hosmc.errors import SimulationError
from hosmc.master.manipulators import InputSignal, ParameterChange, ReferenceGenerator, SensorNoise
from hosmc.master.slave import open_slave
from hosmc.runner import extracted
from hosmc.studies.metrics import REFERENCE_COLUMN


class RigInstance:
    """A Slave with its driven inputs (frame fields, then event targets) and its latest outputs and applied
    inputs; it answers the manipulators as an Execution does (set_input, add_input, set_parameter)."""

    def __init__(self, scenario: Scenario, name: str, fmu: Path, frame_targets: list[str]):
        self.name, self.scenario = name, scenario
        self.slave = open_slave(name, fmu, extracted(fmu))
        self.slave.watch(None)
        self.spec = scenario.fmu(name)
        self.manipulators: list = []
        self.signals: dict = {}
        if scenario.reference is not None and scenario.reference.target == name:
            reference = ReferenceGenerator(name, scenario.reference.signal, reference_width(self.slave))
            self.manipulators.append(reference)
            self.signals[REFERENCE_COLUMN] = reference.value
        mine = lambda qualified: qualified.partition(".")[0] == name
        self.manipulators += [InputSignal(d.target, d.signal) for d in scenario.disturbances if mine(d.target)]
        self.manipulators += [SensorNoise(n.target, n.std, n.seed) for n in scenario.noise if mine(n.target)]
        self.manipulators += [ParameterChange(c.target, c.time_s, c.value) for c in scenario.parameter_changes
                              if mine(c.target)]
        self.inputs: list[str] = []
        for variable in list(frame_targets) + [t.partition(".")[2] for m in self.manipulators for t in m.targets]:
            if variable not in self.inputs:
                self.inputs.append(variable)
        self.frame_slots = [self.inputs.index(v) for v in frame_targets]
        self.slot = {f"{name}.{v}": i for i, v in enumerate(self.inputs)}
        self.start_values = [float(self.slave.variable(v).start or 0.0) for v in self.inputs]
        self.columns = [f"{name}.{o}" for o in self.slave.outputs] + [f"{name}.{v}" for v in self.inputs] + \
            list(self.signals)
        self._initial_state = None

    def start(self, t0: float) -> None:
        """Instantiate and initialize with the scenario's parameters; the state after it is kept (`restore`)."""
        self.slave.instantiate(t0, None, dict(self.spec.parameters))
        self.base = list(self.start_values)
        self.offset = [0.0] * len(self.inputs)
        self.applied = tuple(self.start_values)
        self._send = self.slave.input_sender([self.slave.vr(v) for v in self.inputs])
        self._step, self._read = self.slave.per_step_calls()
        self.outputs = self._read()
        for m in self.manipulators:
            m.simulation_initialized(self, t0)
        self._initial_state = self.slave.get_state()

    def restore(self) -> None:
        """Back to the state right after initialization (a fault's reset): the law's integrators and weights."""
        self.slave.set_state(self._initial_state)
        self.outputs = self._read()

    # --- what the manipulators call (as they call an Execution) -------------------------------------------
    def set_input(self, qualified: str, value: float) -> None:
        self.base[self.slot[qualified]] = value

    def add_input(self, qualified: str, value: float) -> None:
        self.offset[self.slot[qualified]] += value

    def set_parameter(self, qualified: str, value) -> None:
        self.slave.set_value(qualified.partition(".")[2], value)

    # --- a step ---------------------------------------------------------------------------------------------
    def commence(self, t: float) -> None:
        """The events of the step that starts at t (offsets afresh each step, as the Execution's); a refused
        parameter change raises SimulationError (the loop's fail-safe takes it), once."""
        self.offset = [0.0] * len(self.inputs)
        for m in self.manipulators:
            try:
                m.step_commencing(self, t)
            except SimulationError:
                if isinstance(m, ParameterChange):  # refused once, and not tried at every step after
                    m.done = True
                raise

    def take_frame(self, values: list[float]) -> None:
        for slot, value in zip(self.frame_slots, values):
            self.base[slot] = value

    def advance(self, t: float, h: float) -> None:
        """Hand the inputs (base + offset), step from t over h, read every output."""
        self.applied = values = tuple([b + o for b, o in zip(self.base, self.offset)])
        self._send(values)
        self._step(t, h)
        self.outputs = self._read()

    def row(self, t: float) -> tuple:
        return (t, *self.outputs, *self.applied, *(f(t) for f in self.signals.values()))

    def output(self, variable: str) -> int:
        return self.slave.outputs.index(variable)

    def close(self) -> None:
        if self._initial_state is not None:
            try:
                self.slave.free_state(self._initial_state)
            except Exception:  # the instance is going anyway
                pass
            self._initial_state = None
        self.slave.close()
