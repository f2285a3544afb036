"""The Python half of the hosmc FMU binary (binary/python_backend.c under its FMI 2.0 or FMI 3.0 front): one
Instance per instantiation, driving a pythonfmu `Fmi2Slave` through its Python API.

The C half owns the FMI state machine, the host's callbacks, the GIL and the direct binding; this half owns
what needs the model's variables: which value reference is what, which variable may be set in which state
(FMI 2.0 section 4.2.4, FMI 3.0 section 2.3), and turning the slave's log queue and exceptions into statuses
and messages. Under FMI 3.0 the binary expands an array's value reference into its elements' before it
calls here (arrays.py), so this half sees pythonfmu's scalars under both standards.

Every entry point returns (status, payload, messages) and never raises (binary/hosmc_binding.h): an
exception escaping into C would be a crash in someone else's host.
"""
from __future__ import annotations

import traceback
from collections.abc import Callable
from typing import Any

from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String

from .arrays import extents

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
REFUSED = 6  # fmi2Error, and the call changed nothing (binding.h)
INSTANTIATED, INITIALIZATION_MODE, STEP_COMPLETE = 1, 2, 4  # FMI states as binding.h numbers them
KINDS = {0: (Real, "Real", float), 1: (Integer, "Integer", int), 2: (Boolean, "Boolean", bool),
         3: (String, "String", str)}
# FMI 3.0's names of the same kinds, and kind 4: an Enumeration, which FMI 3.0 moves with fmi3Get/SetInt64
KINDS3 = {0: (Real, "Float64", float), 1: (Integer, "Int32", int), 2: (Boolean, "Boolean", bool),
          3: (String, "String", str), 4: (Integer, "Int64", int)}
_CATEGORY = {OK: "logAll", WARNING: "logStatusWarning", DISCARD: "logStatusDiscard", ERROR: "logStatusError",
             FATAL: "logStatusFatal"}

Result = tuple[int, Any, tuple]


def _message(status: int, text: str) -> tuple[int, str, str]:
    return (status, _CATEGORY[status], text)


def _a(word: str) -> str:
    """The word with its indefinite article (an Integer, a Real)."""
    return f"{'an' if word[0] in 'AEIOUaeiou' else 'a'} {word}"


def _refused(text: str) -> Result:
    return (REFUSED, None, (_message(ERROR, text),))


def open_instance(cls: type, instance_name: str, resources: str, visible: bool, fmi: int = 2) -> Result:
    """The instantiation's Python part: the slave object, wrapped (payload: the Instance); `fmi` is the
    standard of the binary's front (2 or 3), which names the functions in messages."""
    try:
        instance = Instance(cls, dict(instance_name=instance_name, resources=resources, visible=bool(visible)), fmi)
    except Exception:
        return (ERROR, None, (_message(ERROR, f"{instance_name}: the slave {cls.__name__} could not be created:\n"
                                       + traceback.format_exc()),))
    return instance.finish(OK, instance)


class Instance:
    """One FMU instance: its slave object and the rules of its variables."""

    def __init__(self, cls: type, kwargs: dict, fmi: int = 2):
        self.cls, self.kwargs, self.fmi = cls, kwargs, fmi
        self.name = kwargs["instance_name"]
        self.slave = cls(**kwargs)
        self.kinds = KINDS3 if fmi == 3 else KINDS

    def _enumerated(self, var) -> bool:
        """Whether an Integer variable is declared an Enumeration (its spec has named items)."""
        return bool(getattr(self.slave, "variable_meta", {}).get(var.name, {}).get("items"))

    # --- results -------------------------------------------------------------------------------------
    def finish(self, status: int, payload: Any = None, extra: tuple = ()) -> Result:
        """The result of a call: the slave's queued messages delivered; an error logged makes it fmi2Error."""
        queue = getattr(self.slave, "log_queue", None)
        messages = list(extra)
        if queue:
            for entry in queue:
                level = int(entry.status)
                messages.append((level, entry.category or _CATEGORY.get(level, "logAll"), str(entry.msg)))
                if level >= ERROR and status < ERROR:
                    status = level
            queue.clear()
        return (status, payload, tuple(messages))

    def _run(self, what: str, call: Callable[[], Any]) -> tuple[Any, tuple, bool]:
        """call() with an exception turned into an error message: (result, messages, raised)."""
        try:
            return call(), (), False
        except Exception:
            return None, (_message(ERROR, f"{self.name}: {what} raised\n{traceback.format_exc()}"),), True

    def drain(self) -> Result:
        """Deliver what the slave logged during a direct step."""
        return self.finish(OK)

    # --- the FMI calls that reach the model ----------------------------------------------------------
    def setup_experiment(self, tolerance: float | None, start: float, stop: float | None) -> Result:
        _, extra, raised = self._run("setup_experiment", lambda: self.slave.setup_experiment(start, stop, tolerance))
        return self.finish(ERROR if raised else OK, None, extra)

    def enter_initialization_mode(self) -> Result:
        _, extra, raised = self._run("enter_initialization_mode", self.slave.enter_initialization_mode)
        return self.finish(ERROR if raised else OK, None, extra)

    def exit_initialization_mode(self) -> Result:
        result, extra, raised = self._run("exit_initialization_mode", self.slave.exit_initialization_mode)
        status = ERROR if raised else OK
        if result is False and not raised and not self.slave.log_queue:  # refused without saying why
            extra = (_message(ERROR, f"{self.name}: exit_initialization_mode refused the parameters"),)
            status = ERROR
        return self.finish(status, None, extra)

    def do_step(self, t: float, h: float) -> Result:
        result, extra, raised = self._run(f"do_step at t = {t!r} s", lambda: self.slave.do_step(t, h))
        return self.finish(ERROR if raised else OK if result is not False else DISCARD, None, extra)

    def terminate(self) -> Result:
        _, extra, raised = self._run("terminate", self.slave.terminate)
        return self.finish(ERROR if raised else OK, None, extra)

    def reset(self) -> Result:
        """fmi2Reset: a new slave object with the start values (the binary binds it again)."""
        try:
            self.slave = self.cls(**self.kwargs)
        except Exception:
            return (ERROR, None, (_message(ERROR, f"{self.name}: reset could not recreate the slave:\n"
                                           + traceback.format_exc()),))
        return self.finish(OK)

    def extents(self) -> Result:
        """FMI 3.0: how many values each value reference moves (arrays.extents of the slave's variables)."""
        rows = [(vr, var.name, (type(var).__name__, var.causality, var.variability))
                for vr, var in self.slave.vars.items()]
        return (OK, extents(rows), ())

    def binding(self) -> Result:
        """The direct binding of a slave that serves one (binding.h), else None."""
        serve = getattr(self.slave, "fmi_binding", None)
        if serve is None:
            return (OK, None, ())
        payload, extra, raised = self._run("fmi_binding", serve)
        return self.finish(ERROR if raised else OK, payload, extra)

    # --- values -------------------------------------------------------------------------------------
    def _type_name(self, var) -> str:
        """The variable's type as this standard names it (an FMI 3.0 Enumeration travels as Int64)."""
        if self.fmi == 3 and isinstance(var, Integer) and self._enumerated(var):
            return "Int64"
        return next((name for c, name, _ in self.kinds.values() if isinstance(var, c)), type(var).__name__)

    def _variable(self, function: str, kind: int, vr: int):
        """The variable at vr if it is of the call's type; else the refusal."""
        var = self.slave.vars.get(vr)
        if var is None or kind not in self.kinds:
            return None, f"{function}: no variable has value reference {vr}"
        type_name = self.kinds[kind][1]
        actual = self._type_name(var)
        if actual != type_name:
            shown = "an Enumeration (Int64)" if self.fmi == 3 and actual == "Int64" else f"{_a(actual)} variable"
            return None, (f"{function}: {var.name} (value reference {vr}) is {shown}, not {_a(type_name)}: "
                          f"use fmi{self.fmi}Get{actual}/fmi{self.fmi}Set{actual}")
        return var, None

    def get(self, kind: int, vrs: tuple[int, ...]) -> Result:
        function = f"fmi{self.fmi}Get{self.kinds[kind][1]}"
        for vr in vrs:
            _, problem = self._variable(function, kind, vr)
            if problem:
                return _refused(f"{self.name}: {problem}")
        getter = (self.slave.get_real, self.slave.get_integer, self.slave.get_boolean, self.slave.get_string,
                  self.slave.get_integer)[kind]
        values, extra, raised = self._run(function, lambda: getter(list(vrs)))
        if raised:
            return self.finish(ERROR, None, extra)
        convert = self.kinds[kind][2]
        try:
            return self.finish(OK, tuple(convert(v) for v in values))
        except (TypeError, ValueError) as err:
            return self.finish(ERROR, None, (_message(ERROR, f"{self.name}: {function}: a value is not a "
                                                      f"{self.kinds[kind][1]} ({err})"),))

    def set(self, kind: int, vrs: tuple[int, ...], values: tuple, state: int) -> Result:
        function = f"fmi{self.fmi}Set{self.kinds[kind][1]}"
        check = getattr(self.slave, "check_parameter", None) if state == STEP_COMPLETE else None
        for vr, value in zip(vrs, values):
            var, problem = self._variable(function, kind, vr)
            if problem is None and (why := settable(var, state, self.fmi)):
                problem = f"{function}: {var.name} (value reference {vr}) {why}"
            if problem is None and check is not None and var.causality == Fmi2Causality.parameter:
                if why := check(var.name, value):  # while stepping a refused value must change nothing
                    problem = f"{function}: {why} (refused while stepping; previous values kept)"
            if problem:
                return _refused(f"{self.name}: {problem}")
        setter = (self.slave.set_real, self.slave.set_integer, self.slave.set_boolean, self.slave.set_string,
                  self.slave.set_integer)[kind]
        _, extra, raised = self._run(function, lambda: setter(list(vrs), list(values)))
        return self.finish(ERROR if raised else OK, None, extra)

    # --- FMU state ----------------------------------------------------------------------------------
    def get_state(self) -> Result:
        state, extra, raised = self._run("get_fmu_state", self.slave._get_fmu_state)
        return self.finish(ERROR if raised else OK, state, extra)

    def set_state(self, state: Any) -> Result:
        _, extra, raised = self._run("set_fmu_state", lambda: self.slave._set_fmu_state(state))
        return self.finish(ERROR if raised else OK, None, extra)

    def serialize(self, state: Any) -> Result:
        data, extra, raised = self._run("serializing the FMU state", lambda: self.cls._fmu_state_to_bytes(state))
        if not raised and not isinstance(data, (bytes, bytearray)):
            return self.finish(ERROR, None, (_message(ERROR, f"{self.name}: the serialized state is not bytes"),))
        return self.finish(ERROR if raised else OK, None if raised else bytes(data), extra)

    def deserialize(self, data: bytes) -> Result:
        try:
            state = self.cls._fmu_state_from_bytes(data)
        except (Exception, RecursionError) as err:  # a crafted or corrupted state: refused, nothing changed
            function = "fmi3DeserializeFMUState" if self.fmi == 3 else "fmi2DeSerializeFMUstate"
            return _refused(f"{self.name}: {function}: serialized state refused "
                            f"({type(err).__name__}: {err}); the slave is unchanged")
        return self.finish(OK, state)


def settable(var, state: int, fmi: int = 2) -> str | None:
    """Why `var` may not be set in this FMI state (FMI 2.0 section 4.2.4, footnotes of fmi2SetXXX; FMI 3.0
    section 2.3: the same rules for co-simulation without event mode), or None."""
    causality, variability = var.causality, var.variability
    if variability == Fmi2Variability.constant:
        return "is a constant"
    if causality == Fmi2Causality.input:
        return None
    if state in (INSTANTIATED, INITIALIZATION_MODE):
        if causality == Fmi2Causality.parameter:
            return None
        return f"is {'an' if causality.name[0] in 'aeiou' else 'a'} {causality.name}: it cannot be set"
    if causality == Fmi2Causality.parameter and variability == Fmi2Variability.tunable:
        return None
    if causality == Fmi2Causality.parameter:
        return (f"is a fixed parameter: it can only be set before fmi{fmi}ExitInitializationMode "
                f"({'FMI 3.0, section 2.3' if fmi == 3 else 'FMI 2.0, 4.2.4'}; only tunable parameters and inputs may "
                "change while stepping)")
    return f"is {'an' if causality.name[0] in 'aeiou' else 'a'} {causality.name}: it cannot be set"
