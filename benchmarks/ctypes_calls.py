"""The per-step FMI calls through ctypes: the call path the compiled hosmc.master._fmi_calls replaced, kept for the
benchmarks' ablation and the tests' comparison (pass it as a Slave's or a run's `calls`)."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from ctypes import CFUNCTYPE, PYFUNCTYPE, c_double, c_int, c_size_t, c_uint, c_void_p


class CtypesBinding:
    """What hosmc.master._fmi_calls.Binding does, through ctypes: the benchmarks' ablation row, and the slow path
    the tests compare the compiled one against."""

    def __init__(self, functions: Sequence[int], component: int, inputs: Sequence[int],
                 real_outputs: Sequence[int], boolean_outputs: Sequence[int], release_gil: bool,
                 on_error: Callable[[str, int], None]):
        unconverted = PYFUNCTYPE(c_int)  # no argument conversion: the arguments below are ctypes already
        self._set_real, self._get_real, self._get_boolean = (unconverted(a) for a in functions[:3])
        prototype = CFUNCTYPE if release_gil else PYFUNCTYPE
        self._do_step = prototype(c_int, c_void_p, c_double, c_double, c_int)(functions[3])
        self._component, self._on_error, self.time_s = c_void_p(component), on_error, 0.0
        self._n_in = len(inputs)
        self._in = ((c_uint * self._n_in)(*inputs), c_size_t(self._n_in), (c_double * self._n_in)())
        self._reals = ((c_uint * len(real_outputs))(*real_outputs), c_size_t(len(real_outputs)),
                       (c_double * len(real_outputs))())
        self._bools = ((c_uint * len(boolean_outputs))(*boolean_outputs), c_size_t(len(boolean_outputs)),
                       (c_int * len(boolean_outputs))())

    def send(self, values: Sequence[float]) -> None:
        if len(values) != self._n_in:
            raise ValueError(f"{self._n_in} value references but {len(values)} values")
        if self._n_in:
            vrs, size, array = self._in
            array[:] = values
            status = self._set_real(self._component, vrs, size, array)
            if status:
                self._on_error("fmi2SetReal", status)

    def step(self, t: float, h: float) -> None:
        self.time_s = t
        status = self._do_step(self._component, t, h, 1)
        if status:
            self._on_error("fmi2DoStep", status)

    def read(self) -> tuple[float, ...]:
        values = []
        vrs, size, array = self._reals
        if len(array):
            status = self._get_real(self._component, vrs, size, array)
            if status:
                self._on_error("fmi2GetReal", status)
            values = array[:]
        vrs, size, flags = self._bools
        if len(flags):
            status = self._get_boolean(self._component, vrs, size, flags)
            if status:
                self._on_error("fmi2GetBoolean", status)
            values += [1.0 if b else 0.0 for b in flags]
        return tuple(values)
