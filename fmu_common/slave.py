"""The slave base of both FMUs: inputs and outputs in C buffers, parameters from spec rows, errors logged
by name, JSON state bytes.

Inputs and outputs live in `array.array` buffers (the "slots"), so that the FMU's binary reads and writes
them without entering Python: asked for `fmi_binding()`, the slave answers with its buffers, the layout of
every slot and its direct step (the protocol is binary/hosmc_binding.h). The binary holds each buffer
through the buffer protocol, which pins it: code changes the arrays in place only (`fill`, `packer`).
Anything else (parameters, other types) goes through pythonfmu's get/set, which read the same storage.
"""
from __future__ import annotations

import json
import math
import traceback
from array import array
from collections.abc import Callable, Iterable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from .parameters import ParamSpec, check_values

BINDING_VERSION = 3  # binary/hosmc_binding.h: HOSMC_BINDING_VERSION
KIND_REAL, KIND_BOOLEAN = 0, 1  # HOSMC_KIND_*
STEP_LOGGED, STEP_REFUSED, STEP_RAISED = 1, 2, 4  # HOSMC_STEP_*: bits of _direct_step's result


def real_slots(count: int) -> array:
    """Storage for `count` Real inputs or outputs (C doubles)."""
    return array("d", [0.0] * count)


def flag_slots(count: int) -> array:
    """Storage for `count` Boolean outputs (C ints, as fmi2Boolean)."""
    return array("i", [0] * count)


def fill(store: array, values: Iterable[float]) -> None:
    """Overwrite every slot in place (the binary holds the buffer); ValueError on a length mismatch."""
    new = array(store.typecode, values)
    if len(new) != len(store):
        raise ValueError(f"{len(new)} values for {len(store)} slots")
    store[:] = new


def packer(store: array) -> Callable[..., None]:
    """pack(*values): overwrite every slot of `store` in place in one C call (the hot-path twin of fill)."""
    import struct

    layout = struct.Struct(f"={len(store)}{store.typecode}")
    return lambda *values: layout.pack_into(store, 0, *values)


class HosmcSlave(Fmi2Slave):
    """A pythonfmu slave whose inputs and outputs the hosmc binary serves from C buffers."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.variable_meta: dict[str, dict] = {}  # unit, min, max: copied into modelDescription.xml at build
        self._read_slots: dict[int, tuple[array, int]] = {}
        self._write_slots: dict[int, tuple[array, int]] = {}
        self._table_entries: list[tuple] = []  # (vr, kind, writable, store, index) of every slot
        self._specs: dict[str, ParamSpec] = {}

    # --- registration -------------------------------------------------------------------------------
    def register_slot(self, name: str, store: array, index: int, causality: Fmi2Causality, description: str,
                      unit: str | None = None) -> None:
        """A Real input or output held in store[index]: registered for pythonfmu, and indexed for speed."""
        writable = causality == Fmi2Causality.input
        self.register_variable(Real(name, causality=causality, description=description,
                                    getter=lambda: store[index],
                                    setter=(lambda v: store.__setitem__(index, v)) if writable else None))
        vr = len(self.vars) - 1
        self._read_slots[vr] = (store, index)
        if writable:
            self._write_slots[vr] = (store, index)
        self._table_entries.append((vr, KIND_REAL, int(writable), store, index))
        self.variable_meta[name] = {"unit": unit, "min": None, "max": None}

    def register_flag(self, name: str, store: array, index: int, description: str) -> None:
        """A discrete Boolean output held in store[index] (0 or 1), which the model updates itself."""
        self.register_variable(Boolean(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       description=description, getter=lambda: bool(store[index])))
        self._table_entries.append((len(self.vars) - 1, KIND_BOOLEAN, 0, store, index))

    def register_parameter(self, spec: ParamSpec, getter: Callable[[], float], setter: Callable[[float], None]) -> None:
        """A parameter from its spec row: fixed ones are refused after initialization by the binary."""
        kind = Integer if spec.kind == "integer" else Real
        variability = Fmi2Variability.tunable if spec.tunable else Fmi2Variability.fixed
        self.register_variable(kind(spec.name, causality=Fmi2Causality.parameter, variability=variability,
                                    description=spec.description, getter=getter, setter=setter))
        self.variable_meta[spec.name] = {"unit": spec.unit, "min": spec.min, "max": spec.max, "items": spec.items,
                                         "type_name": spec.type_name}
        self._specs[spec.name] = spec

    def check_parameter(self, name: str, value: float) -> str | None:
        """Why one new value of a parameter is refused on its own (type, finiteness, range), or None; the
        adapter asks while stepping, so that a refused tunable change is refused by the fmi2Set call itself."""
        spec = self._specs.get(name)
        problems = check_values([spec], {name: value}) if spec else []
        return str(problems[0]) if problems else None

    # --- the binary's direct binding ----------------------------------------------------------------
    def fmi_binding(self) -> tuple:
        """(version, buffers, layout, step) for the binary (binary/hosmc_binding.h)."""
        buffers: list[array] = []
        layout = []
        for vr, kind, writable, store, index in self._table_entries:
            position = next((i for i, b in enumerate(buffers) if b is store), None)
            if position is None:
                buffers.append(store)
                position = len(buffers) - 1
            layout.append((vr, kind, writable, position, index))
        return (BINDING_VERSION, tuple(buffers), tuple(layout), self._direct_step)

    def _direct_step(self, current_time: float, step_size: float) -> int:
        """fmi2DoStep as the binary calls it: the STEP_* bits say whether messages are queued, the step was
        refused, or it raised (then the traceback is among the messages)."""
        try:
            code = 0 if self.do_step(current_time, step_size) else STEP_REFUSED
        except Exception:
            self.log(f"{self.instance_name}: doStep at t = {current_time!r} s raised\n{traceback.format_exc()}",
                     Fmi2Status.error)
            code = STEP_RAISED
        return code | STEP_LOGGED if self.log_queue else code

    # --- values -------------------------------------------------------------------------------------
    def get_real(self, vrs):
        try:
            return [store[i] for store, i in map(self._read_slots.__getitem__, vrs)]
        except KeyError:  # parameters: pythonfmu's checked path
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        try:
            slots = [self._write_slots[vr] for vr in vrs]
        except KeyError:
            return super().set_real(vrs, values)
        for (store, i), value in zip(slots, values):
            store[i] = value

    def _fail(self, message: str) -> bool:
        """Log an error naming this instance; the binary turns the call's status into fmi2Error."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    # --- FMU state ----------------------------------------------------------------------------------
    def _restore_state(self, state: dict) -> None:  # pragma: no cover - each slave says what its state is
        raise NotImplementedError

    def _set_fmu_state(self, state) -> None:
        """Restore a state; a malformed one is refused with an error (fmi2Error) and changes nothing."""
        if not isinstance(state, dict):
            self._fail(f"FMU state refused: not a state of this FMU ({type(state).__name__})")
            return
        saved = self._get_fmu_state()
        try:
            self._restore_state(state)
        except Exception as err:  # all or nothing: whatever a field's restore met, every field goes back
            self._restore_state(saved)
            self._fail(f"FMU state refused: {err!r} (the previous state is kept)")

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return json.dumps(state, allow_nan=False).encode("utf-8")  # JSON, never pickle: a state cannot run code

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        """Strict JSON: no NaN or infinity (1e999 included), and an object. ValueError (or json's RecursionError
        for a crafted nesting) says why a state is refused: fmi2Error, the instance unchanged."""
        def finite(text: str) -> float:
            value = float(text)
            if not math.isfinite(value):
                raise ValueError(f"the number {text} is not finite")
            return value

        def refuse(token: str) -> float:
            raise ValueError(f"{token} is not a finite number")

        def integer(text: str) -> int:  # every number of a state is a double or a small count
            if len(text.lstrip("-")) > 18:
                raise ValueError(f"the integer {text[:24]}{'...' if len(text) > 24 else ''} is too large for a "
                                 "state's number")
            return int(text)

        text = bytes(state).decode("utf-8")
        value = json.loads(text, parse_float=finite, parse_int=integer, parse_constant=refuse)
        if not isinstance(value, dict):
            raise ValueError(f"not a JSON object but a {type(value).__name__}")
        return value
