"""What both pythonfmu slaves share (the plant FMU ships a copy): fast value access, error logging,
JSON state bytes.

pythonfmu's own get_real/set_real check every variable's type and convert every value on each call;
on the hot path of a co-simulation step that costs more than the model. These look the getter or setter
up by value reference and fall back to pythonfmu's checks for anything else.

Inputs and outputs live in C arrays (`array.array`, the "slots"), so that the FMU's C front can read
and write them without entering Python at all: asked for the Real at SLOT_TABLE_VR (a value reference
that is in no model description), the slave answers with the address of a table of every slot:
    [SLOT_TABLE_MAGIC, SLOT_TABLE_VERSION, count, id(slave), id(the class's _direct_step function),
     then per slot: value reference, kind, writable, address]
kind 0 is a Real (a C double), 1 a Boolean (a C int). The arrays are pinned (a memoryview is held on
each), so they can never be resized or moved while the instance lives; code changes them in place only.
The front also calls `_direct_step(slave, t, h)` itself for fmi2DoStep; its result says whether messages
wait in the log queue, which the front then has pythonfmu deliver. Both objects are borrowed: pythonfmu
keeps the slave alive until fmi2FreeInstance or fmi2Reset, the class keeps the function.
"""
import json
import struct
import traceback
from array import array
from typing import Callable, Iterable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

SLOT_TABLE_VR = 0x7FFFFF00  # the FMI front asks for this "Real" right after instantiation and reset
SLOT_TABLE_MAGIC = 0x484F534D  # "HOSM"
SLOT_TABLE_VERSION = 2
_REAL, _BOOLEAN = 0, 1
STEP_LOGGED, STEP_REFUSED, STEP_RAISED = 1, 2, 4  # bits of _direct_step's result


def real_slots(count: int) -> array:
    """Storage for `count` Real inputs or outputs (C doubles)."""
    return array("d", [0.0] * count)


def flag_slots(count: int) -> array:
    """Storage for `count` Boolean outputs (C ints, as fmi2Boolean)."""
    return array("i", [0] * count)


def fill(store: array, values: Iterable[float]) -> None:
    """Overwrite every slot in place (the C front holds their addresses); ValueError on a length mismatch."""
    new = array(store.typecode, values)
    if len(new) != len(store):
        raise ValueError(f"{len(new)} values for {len(store)} slots")
    store[:] = new


def packer(store: array) -> Callable[..., None]:
    """pack(*values): overwrite every slot of `store` in place in one C call (the hot-path twin of fill)."""
    layout = struct.Struct(f"={len(store)}{store.typecode}")
    return lambda *values: layout.pack_into(store, 0, *values)


class HosmcSlave(Fmi2Slave):
    """Inputs and outputs live in C arrays ("slots"); get_real/set_real index them by value reference."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._read_slots: dict[int, tuple[array, int]] = {}
        self._write_slots: dict[int, tuple[array, int]] = {}
        self._table_entries: list[tuple] = []  # (vr, kind, writable, store, index) of every slot

    def register_slot(self, name: str, store: array, index: int, causality: Fmi2Causality, description: str,
                      **attributes) -> None:
        """A Real input or output held in store[index]: registered for pythonfmu, and indexed for speed."""
        writable = causality == Fmi2Causality.input
        self.register_variable(Real(name, causality=causality, description=description,
                                    getter=lambda: store[index],
                                    setter=(lambda v: store.__setitem__(index, v)) if writable else None,
                                    **attributes))
        vr = len(self.vars) - 1
        self._read_slots[vr] = (store, index)
        if writable:
            self._write_slots[vr] = (store, index)
        self._table_entries.append((vr, _REAL, int(writable), store, index))

    def register_flag(self, name: str, store: array, index: int, description: str) -> None:
        """A discrete Boolean output held in store[index] (0 or 1), which the model updates itself."""
        self.register_variable(Boolean(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       description=description, getter=lambda: bool(store[index])))
        self._table_entries.append((len(self.vars) - 1, _BOOLEAN, 0, store, index))

    def _slot_table_address(self) -> float:
        """The address of the slot table (see the module docstring), built once; exact as a double."""
        if "_slot_table" not in self.__dict__:
            rows = []
            self._pins = []
            for vr, kind, writable, store, index in self._table_entries:
                if not any(pin.obj is store for pin in self._pins):
                    self._pins.append(memoryview(store))  # from now on the array cannot be resized
                rows += [vr, kind, writable, store.buffer_info()[0] + index * store.itemsize]
            self._slot_table = array("d", [SLOT_TABLE_MAGIC, SLOT_TABLE_VERSION, len(self._table_entries),
                                           id(self), id(type(self)._direct_step)] + rows)
            self._pins.append(memoryview(self._slot_table))
        return float(self._slot_table.buffer_info()[0])

    def _direct_step(self, current_time: float, step_size: float) -> int:
        """fmi2DoStep as the FMI front calls it (pythonfmu's own path costs more than the plant's step):
        the STEP_* bits say whether messages are queued, the step was refused, or it raised."""
        try:
            code = 0 if self.do_step(current_time, step_size) else STEP_REFUSED
        except Exception:  # what pythonfmu would report as fmi2Fatal, with the traceback
            self.log(f"{self.instance_name}: doStep raised\n{traceback.format_exc()}", Fmi2Status.fatal)
            code = STEP_RAISED
        return code | STEP_LOGGED if self.log_queue else code

    def get_real(self, vrs):
        try:
            return [store[i] for store, i in map(self._read_slots.__getitem__, vrs)]
        except KeyError:  # parameters: pythonfmu's checked path
            if list(vrs) == [SLOT_TABLE_VR]:
                return [self._slot_table_address()]
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        try:
            slots = [self._write_slots[vr] for vr in vrs]
        except KeyError:
            return super().set_real(vrs, values)
        for (store, i), value in zip(slots, values):
            store[i] = value

    def _fail(self, message: str) -> bool:
        """Log an error naming this instance; the FMI front turns the call's status into fmi2Error."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    def _restore_state(self, state: dict) -> None:  # pragma: no cover - each slave says what its state is
        raise NotImplementedError

    def _set_fmu_state(self, state) -> None:
        """Restore a state; a malformed one is refused with an error (fmi2Error) and changes nothing."""
        if not isinstance(state, dict) or "__refused__" in state:
            self._fail("FMU state refused: " + (state.get("__refused__", "") if isinstance(state, dict) else
                                                 f"not a state of this FMU ({type(state).__name__})"))
            return
        saved = self._get_fmu_state()
        try:
            self._restore_state(state)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
            self._restore_state(saved)
            self._fail(f"FMU state refused: {err!r} (the previous state is kept)")

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return json.dumps(state).encode("utf-8")  # JSON, never pickle: a state file cannot run code

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        """pythonfmu calls this on the class (no instance to log with): a malformed state becomes a marker
        that fmi2SetFMUstate then refuses with fmi2Error."""
        try:
            value = json.loads(bytes(state).decode("utf-8"))
            if isinstance(value, dict):
                return value
            problem = "not a JSON object"
        except (UnicodeDecodeError, ValueError) as err:
            problem = f"not JSON ({err})"
        return {"__refused__": f"serialized state {problem}; states are JSON and nothing else is read"}
