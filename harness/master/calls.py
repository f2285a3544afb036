"""The per-step FMI calls of one instance: send(values), step(t, h), read(), and `time_s`.

One call path: the compiled hosmc.master._fmi_calls.Binding (`pip install` compiles harness/master/fmi_calls.c;
the C compiler that builds the FMUs' binary is required anyway). It keeps the GIL during the value calls
and, for a Python FMU, during doStep (it takes the GIL anyway); a compiled FMU's doStep lets other Python
threads run. Any status but fmi2OK calls on_error(function, status), which raises. A Slave may be given
another class with the same constructor (the benchmarks' ctypes ablation, benchmarks/ctypes_calls.py).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from ctypes import c_void_p, cast

FUNCTIONS = ("fmi2SetReal", "fmi2GetReal", "fmi2GetBoolean", "fmi2DoStep")
FUNCTIONS3 = ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3GetBoolean", "fmi3DoStep")


def compiled():
    """The compiled Binding class; ImportError saying what to do when the install could not build it."""
    try:
        from hosmc.master._fmi_calls import Binding
    except ImportError as err:
        raise ImportError("hosmc.master._fmi_calls is not built: reinstall with a C compiler and the Python headers "
                          f"(pip install -e .), which building the FMUs needs anyway ({err})") from None
    return Binding


def binding(dll, component: int, inputs: Sequence[int], real_outputs: Sequence[int],
            boolean_outputs: Sequence[int], release_gil: bool, on_error: Callable[[str, int], None], kind=None):
    """The per-step calls of the instance `component` of the library `dll` (an fmpy FMU's); `kind` is the
    binding class (default: the compiled one)."""
    functions = tuple(cast(getattr(dll, name), c_void_p).value for name in FUNCTIONS)
    return (kind or compiled())(functions, component, list(inputs), list(real_outputs), list(boolean_outputs),
                                release_gil, on_error)


def binding3(dll, component: int, inputs: tuple, template: Sequence[float], real_outputs: tuple,
             boolean_outputs: tuple, release_gil: bool, on_error: Callable[[str, int], None], kind=None):
    """The FMI 3.0 per-step calls: each direction a plan (value references, values they move, position of each
    exchanged value: fmi3_slave.plan); `template` the input values before the first send."""
    if kind is not None and kind is not compiled():
        raise TypeError(f"{kind.__name__} drives FMI 2.0 instances only: FMI 3.0 takes the compiled Binding")
    functions = tuple(cast(getattr(dll, name), c_void_p).value for name in FUNCTIONS3)
    return (kind or compiled())(functions, component, inputs, real_outputs, boolean_outputs, release_gil, on_error,
                                fmi=3, template=list(template))
