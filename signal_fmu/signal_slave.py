"""pythonfmu slave SignalSource: outputs y[1..k] = the signal and its first k - 1 derivatives at the end of
each step (after initialization: at the start time), the same functions as the master's manipulators, so a
master that connects it where the scenario's reference or disturbance acts computes the same run."""
from __future__ import annotations

import math

from pythonfmu import DefaultExperiment, Fmi2Causality

from ..fmu_common.parameters import ParamSpec, check_values
from ..fmu_common.signals import Constant, Pulse, Ramp, Sine, Step
from ..fmu_common.slave import HosmcSlave, packer, real_slots

KINDS = {0: "constant", 1: "step", 2: "pulse", 3: "ramp", 4: "sine"}
_P = ParamSpec
PARAMETERS = [
    _P("kind", 1, "Signal: 0 constant (amplitude), 1 step, 2 pulse, 3 ramp, 4 sine", kind="integer", min=0, max=4,
       tunable=False),
    _P("amplitude", 0.0, "Constant value, step or pulse height, sine amplitude"),
    _P("time_s", 0.0, "Step, pulse or ramp start time", unit="s"),
    _P("initial", 0.0, "Value before a step"),
    _P("duration_s", 0.0, "Pulse duration", unit="s", min=0.0),
    _P("slope_per_s", 0.0, "Ramp slope per second", unit="1/s"),
    _P("end_time_s", 1e300, "Ramp end time (1e300: never)", unit="s"),
    _P("frequency_rad_s", 1.0, "Sine frequency", unit="rad/s"),
    _P("phase_rad", 0.0, "Sine phase", unit="rad"),
    _P("offset", 0.0, "Sine offset"),
]


def signal_of(p: dict):
    """The signal the parameter values describe."""
    kind = KINDS[int(p["kind"])]
    if kind == "constant":
        return Constant(p["amplitude"])
    if kind == "step":
        return Step(p["time_s"], p["amplitude"], p["initial"])
    if kind == "pulse":
        return Pulse(p["time_s"], p["duration_s"], p["amplitude"])
    if kind == "ramp":
        return Ramp(p["time_s"], p["slope_per_s"], math.inf if p["end_time_s"] >= 1e300 else p["end_time_s"])
    return Sine(p["amplitude"], p["frequency_rad_s"], p["phase_rad"], p["offset"])


def parameters_of(signal) -> dict:
    """The parameter values of a signal (the inverse of signal_of); ValueError for a kind it cannot carry."""
    if isinstance(signal, Constant):
        return {"kind": 0, "amplitude": signal.value}
    if isinstance(signal, Step):
        return {"kind": 1, "time_s": signal.time_s, "amplitude": signal.amplitude, "initial": signal.initial}
    if isinstance(signal, Pulse):
        return {"kind": 2, "time_s": signal.time_s, "duration_s": signal.duration_s, "amplitude": signal.amplitude}
    if isinstance(signal, Ramp):
        end = 1e300 if math.isinf(signal.end_time_s) else signal.end_time_s
        return {"kind": 3, "time_s": signal.time_s, "slope_per_s": signal.slope_per_s, "end_time_s": end}
    if isinstance(signal, Sine):
        return {"kind": 4, "amplitude": signal.amplitude, "frequency_rad_s": signal.frequency_rad_s,
                "phase_rad": signal.phase_rad, "offset": signal.offset}
    raise ValueError(f"a {type(signal).__name__} signal cannot be carried by the signal FMU (tables and csv files "
                     "have no FMI 2.0 scalar form)")


class SignalSource(HosmcSlave):
    """A reference or disturbance signal as an FMU: y[i] is its derivative of order i - 1."""

    author = "hosmc developers"
    description = "A time signal (constant, step, pulse, ramp, sine) and its derivatives, for self-contained SSPs"
    version = "0.1.0"

    def __init__(self, outputs: int = 1, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
        self.params = {s.name: s.default for s in PARAMETERS}
        self._y = real_slots(outputs)
        self._pack = packer(self._y)
        self._start_s = 0.0
        self._signal = None
        self._built_from: tuple = ()  # the parameter values _signal was made from
        for spec in PARAMETERS:
            self.register_parameter(spec, lambda name=spec.name: self.params[name],
                                    lambda v, name=spec.name: self.params.__setitem__(name, v))
        for i in range(outputs):
            self.register_slot(f"y[{i + 1}]", self._y, i, Fmi2Causality.output,
                               "The signal" if i == 0 else f"Its derivative of order {i}")

    def _publish(self, t: float) -> None:
        self._pack(*(self._signal.derivative(t, order) for order in range(len(self._y))))

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_s = start_time

    def exit_initialization_mode(self):
        problems = check_values(PARAMETERS, self.params)
        if problems:
            return self._fail("; ".join(str(p) for p in problems))
        self._signal = signal_of(self.params)
        self._built_from = tuple(self.params.values())
        self._publish(self._start_s)
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if tuple(self.params.values()) != self._built_from:  # a tunable changed while stepping: the signal follows
            self._signal = signal_of(self.params)
            self._built_from = tuple(self.params.values())
        self._publish(current_time + step_size)
        return True

    def _get_fmu_state(self) -> dict:
        return {"params": dict(self.params), "start_s": self._start_s, "y": list(self._y)}

    def _restore_state(self, state: dict) -> None:
        self.params = dict(state["params"])
        self._start_s = float(state["start_s"])
        self._signal = signal_of(self.params)
        self._built_from = tuple(self.params.values())
        self._pack(*state["y"])
