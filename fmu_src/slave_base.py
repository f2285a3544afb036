"""What both pythonfmu slaves share (the plant FMU ships a copy): fast value access, error logging,
JSON state bytes.

pythonfmu's own get_real/set_real check every variable's type and convert every value on each call;
on the hot path of a co-simulation step that costs more than the model. These look the getter or setter
up by value reference and fall back to pythonfmu's checks for anything else.
"""
import json

from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class HosmcSlave(Fmi2Slave):
    """Inputs and outputs live in plain lists ("slots"); get_real/set_real index them by value reference."""

    def register_slot(self, name: str, store: list, index: int, causality: Fmi2Causality, description: str,
                      **attributes) -> None:
        """A Real input or output held in store[index]: registered for pythonfmu, and indexed for speed."""
        writable = causality == Fmi2Causality.input
        self.register_variable(Real(name, causality=causality, description=description,
                                    getter=lambda: store[index],
                                    setter=(lambda v: store.__setitem__(index, v)) if writable else None,
                                    **attributes))
        vr = len(self.vars) - 1
        if "_read_slots" not in self.__dict__:
            self._read_slots, self._write_slots = {}, {}
        self._read_slots[vr] = (store, index)
        if writable:
            self._write_slots[vr] = (store, index)

    def get_real(self, vrs):
        try:
            return [store[i] for store, i in map(self._read_slots.__getitem__, vrs)]
        except (KeyError, AttributeError):  # parameters: pythonfmu's checked path
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        try:
            slots = [self._write_slots[vr] for vr in vrs]
        except (KeyError, AttributeError):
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
