"""Fmi3Slave: one FMI 3.0 co-simulation instance, driven through fmpy's FMU3Slave, for the same master.

The master and the scenario checks speak FMI 2.0's words (Real, Integer, a value reference per name), so this
class shows an FMI 3.0 FMU in them: every variable as a view with the FMI 2.0 type name, and every element of
an array under its structured name (`x[1]`, `x[2]`: FMI 3.0, 2.4.7.5.1, 1-based as this project's FMI 2.0
builds number them). A scenario thus connects `plant.theta` to `controller.x[1]` whichever standard either FMU
follows. Elements travel as their arrays: the per-step calls set and get whole arrays (calls.binding3), the
elements the master does not drive keeping the values the instance had after initialization.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fmpy.fmi3 import FMU3Slave

from hosmc.master import calls
from hosmc.master.slave import Slave

FMI2_TYPE = {"Float64": "Real", "Float32": "Real", "Enumeration": "Enumeration", "Boolean": "Boolean",
             "String": "String", **{t: "Integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                                                            "Int64", "UInt64")}}


@dataclass(frozen=True)
class Variable:
    """A variable, or one element of an array, as the master sees it. `valueReference` is the FMI 3.0 value
    reference for a scalar, (value reference, element index) for an element."""

    name: str
    valueReference: object
    causality: str
    variability: str
    type: str  # FMI 2.0's name of the type, which the scenario checks use
    fmi3_type: str
    start: object
    unit: str | None
    description: str | None


def _length(var) -> int:
    """The number of elements of a variable (1 for a scalar); arrays with structural sizes are refused."""
    length = 1
    for dimension in var.dimensions:
        if dimension.start is None:
            raise ValueError(f"{var.name}: an array sized by a structural parameter is not supported")
        length *= int(dimension.start)
    return length


def views(model) -> dict[str, Variable]:
    """Every variable of an FMI 3.0 model description by name, arrays' elements as name[1] .. name[k]."""
    found = {}
    for var in model.modelVariables:
        unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
        common = dict(causality=var.causality, variability=var.variability, type=FMI2_TYPE.get(var.type, var.type),
                      fmi3_type=var.type, unit=unit, description=var.description)
        if not var.dimensions:
            found[var.name] = Variable(var.name, var.valueReference, start=var.start, **common)
            continue
        starts = str(var.start).split() if var.start is not None else []
        length = _length(var)
        for i in range(length):
            name = f"{var.name}[{i + 1}]"
            found[name] = Variable(name, (var.valueReference, i), start=starts[i] if i < len(starts) else None,
                                   **common)
    return found


def plan(handles: Sequence, lengths: dict[int, int]) -> tuple[list[int], int, list[int]]:
    """(value references, number of values, position of each handle's value among them) of a call that moves
    `handles` (value references, or (value reference, element) of arrays): each array once, whole."""
    vrs: list[int] = []
    offsets: dict[int, int] = {}
    count = 0
    for handle in handles:
        vr = handle[0] if isinstance(handle, tuple) else handle
        if vr not in offsets:
            offsets[vr] = count
            vrs.append(vr)
            count += lengths.get(vr, 1)
    positions = [offsets[h[0]] + h[1] if isinstance(h, tuple) else offsets[h] for h in handles]
    return vrs, count, positions


class Fmi3Slave(Slave):
    """An FMI 3.0 instance with the Slave's interface (names, per-step calls, states, release and close)."""

    fmi = 3
    STATE_CALLS = {"get": ("fmi3GetFMUState", "getFMUState"), "set": ("fmi3SetFMUState", "setFMUState"),
                   "serialize": ("fmi3SerializeFMUState", "serializeFMUState"),
                   "deserialize": ("fmi3DeserializeFMUState", "deserializeFMUState"),
                   "free": ("fmi3FreeFMUState", "freeFMUState")}

    def _read_variables(self) -> None:
        self.variables = views(self.model)
        self._lengths = {v.valueReference: _length(v) for v in self.model.modelVariables if v.dimensions}
        self.real_outputs = [n for n, v in self.variables.items() if v.causality == "output" and v.type == "Real"]
        self.bool_outputs = [n for n, v in self.variables.items() if v.causality == "output" and v.type == "Boolean"]

    def _make_callbacks(self) -> None:
        self._callbacks = None  # fmpy wraps and keeps the FMI 3.0 logger itself (instantiate)

    def _on_log3(self, env, status, category, message) -> None:
        self._on_log(env, None, status, category, message)

    def _new_fmu(self):
        return FMU3Slave(guid=self.model.guid, unzipDirectory=str(self.unzip_dir),
                         modelIdentifier=self.model.coSimulation.modelIdentifier, instanceName=self.name)

    def _instantiate(self, fmu) -> None:
        fmu.instantiate(loggingOn=True, logMessage=self._on_log3)  # this instance's own logger

    def _enter_initialization(self, start_time_s: float, stop_time_s: float | None) -> None:
        self._call("fmi3EnterInitializationMode", self._fmu.enterInitializationMode, None, start_time_s, stop_time_s)

    def _bind_hot_path(self) -> None:
        fmu = self._fmu
        python_fmu = "PythonFMU" in (self.model.generationTool or "")  # its doStep takes the GIL anyway

        def bind(inputs, reals=(), bools=()):
            ins = plan(inputs, self._lengths)
            template = fmu.getFloat64(ins[0], ins[1]) if ins[0] else []  # the undriven elements keep these
            return calls.binding3(fmu.dll, fmu.component, ins, template, plan(reals, self._lengths),
                                  plan(bools, self._lengths), not python_fmu, self._raise, self.calls_kind)

        self._bind = bind
        self._main = self._bind((), self._out_real_vrs, self._out_bool_vrs)
        self._main.time_s = self._start_s

    def set_value(self, name: str, value) -> None:
        var = self.variable(name)
        if isinstance(var.valueReference, tuple):  # one element: the array is read, changed and written whole
            vr, index = var.valueReference
            values = self._call(f"fmi3GetFloat64({name})", self._fmu.getFloat64, [vr], self._lengths[vr])
            values[index] = float(value)
            self._call(f"fmi3SetFloat64({name})", self._fmu.setFloat64, [vr], values)
            return
        kind = "Int64" if var.fmi3_type == "Enumeration" else var.fmi3_type
        setter = getattr(self._fmu, f"set{kind}")
        if var.type in ("Integer", "Enumeration"):
            value = int(value)
        self._call(f"fmi3Set{kind}({name})", setter, [var.valueReference], [value])
