"""What both pythonfmu slaves share (the plant FMU ships a copy): fast value access, error logging,
JSON state bytes.

pythonfmu's own get_real/set_real check every variable's type and convert every value on each call;
on the hot path of a co-simulation step that costs more than the model. These look the getter or setter
up by value reference and fall back to pythonfmu's checks for anything else.
"""
import json

from pythonfmu import Fmi2Slave, Real
from pythonfmu.enums import Fmi2Status


class HosmcSlave(Fmi2Slave):
    _real_get = None
    _real_set = None

    def _index_reals(self) -> None:
        reals = [v for v in self.vars.values() if isinstance(v, Real)]
        self._real_get = {v.value_reference: v.getter for v in reals}
        self._real_set = {v.value_reference: v.setter for v in reals if v.setter is not None}

    def get_real(self, vrs):
        if self._real_get is None:
            self._index_reals()
        try:
            getters = self._real_get
            return [getters[vr]() for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        if self._real_set is None:
            self._index_reals()
        setters = self._real_set
        if all(vr in setters for vr in vrs):
            for vr, value in zip(vrs, values):
                setters[vr](value)
        else:
            super().set_real(vrs, values)

    def _fail(self, message: str) -> bool:
        """Log an error naming this instance; the FMI front turns the call's status into fmi2Error."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return json.dumps(state).encode("utf-8")  # JSON, never pickle: a state file cannot run code

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        return json.loads(state.decode("utf-8"))
