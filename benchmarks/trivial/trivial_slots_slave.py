"""The trivial FMU again, as a HosmcSlave: the floor of the hosmc binary's direct binding."""
from pythonfmu import Fmi2Causality

from hosmc.fmu_common.slave import HosmcSlave, real_slots


class TrivialSlots(HosmcSlave):
    description = "out = in, through the direct binding of the hosmc binary"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.variable_meta: dict = {}
        self._in, self._out = real_slots(1), real_slots(1)
        self.register_slot("u_in", self._in, 0, Fmi2Causality.input, "input")
        self.register_slot("out", self._out, 0, Fmi2Causality.output, "the input")

    def do_step(self, current_time, step_size):
        self._out[0] = self._in[0]
        return True
