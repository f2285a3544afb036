"""Slave: one FMI 2.0 co-simulation instance driven through fmpy's FMU2Slave (open_slave picks the FMI 3.0
twin, fmi3_slave.Fmi3Slave, for an FMI 3.0 FMU).

Value references are looked up by name from the model description; every failed call becomes a
SimulationError naming the instance, the FMI function, the status and the simulation time, with the
FMU's own last log messages; `close` always terminates and frees the instance and unloads its library
(so that no host process exits with an FMU's library still loaded).
"""
from __future__ import annotations

import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)

from hosmc.builder.unpack import safe_extract
from hosmc.errors import ScenarioError, SimulationError
from hosmc.master import calls

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]


def major_version(model) -> int:
    """The FMI version a model description (fmpy's) declares: 2 or 3."""
    return int(str(model.fmiVersion).split(".")[0])


def open_slave(name: str, fmu: str | Path, unzip_dir: str | Path | None = None, calls_kind=None) -> Slave:
    """The instance class its model description asks for: a Slave for FMI 2.0, an Fmi3Slave for FMI 3.0."""
    model = read_model_description(str(fmu))
    if major_version(model) == 3:
        from hosmc.master.fmi3_slave import Fmi3Slave

        return Fmi3Slave(name, fmu, unzip_dir, calls_kind, model)
    return Slave(name, fmu, unzip_dir, calls_kind, model)


def named_variables(fmu: str | Path) -> dict:
    """An FMU's variables by the names scenarios use (FMI 3.0 arrays as their elements, fmi3_slave.views)."""
    model = read_model_description(str(fmu))
    if major_version(model) == 3:
        from hosmc.master.fmi3_slave import views

        return views(model)
    return {v.name: v for v in model.modelVariables}


class Slave:
    """An FMU instance with name-based access; `outputs` are all its Real and Boolean outputs."""

    fmi = 2

    def __init__(self, name: str, fmu: str | Path, unzip_dir: str | Path | None = None, calls_kind=None,
                 model=None):
        self.name = name
        self.calls_kind = calls_kind  # the per-step binding class (hosmc.master.calls; None: the compiled one)
        self.fmu_path = Path(fmu)
        self.model = model if model is not None else read_model_description(str(fmu))
        if self.model.coSimulation is None:
            raise ScenarioError(str(fmu), name, "the FMU does not support co-simulation")
        self._own_dir = unzip_dir is None
        self.unzip_dir = Path(unzip_dir) if unzip_dir else safe_extract(self.fmu_path, Path(tempfile.mkdtemp()))
        self._read_variables()
        self.watch(None)
        self.messages: list[str] = []
        self._start_s = 0.0
        self._main = None  # the per-step calls, bound after each initialization
        self._senders: dict[tuple, object] = {}  # set_real's, by value references
        self._bind = None  # makes the per-step calls of the current instance
        self._fmu: FMU2Slave | None = None
        self._initialized = False
        self._failed = False  # the instance answered fmiError or worse: fmiTerminate is not allowed then
        self._make_callbacks()

    def _read_variables(self) -> None:
        self.variables = {v.name: v for v in self.model.modelVariables}
        self.real_outputs = [v.name for v in self.model.modelVariables if v.causality == "output" and v.type == "Real"]
        self.bool_outputs = [v.name for v in self.model.modelVariables
                             if v.causality == "output" and v.type == "Boolean"]

    def _make_callbacks(self) -> None:
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy.logging.addLoggerProxy: it keeps one callback for the whole process, so with two
        # instances every message would reach the last one. Our FMU binary formats messages itself.

    def watch(self, names: set[str] | None) -> None:
        """Read only these outputs each step (None: all); call before `instantiate`."""
        reals = [n for n in self.real_outputs if names is None or n in names]
        bools = [n for n in self.bool_outputs if names is None or n in names]
        self.outputs = reals + bools
        self._out_real_vrs = [self.variables[n].valueReference for n in reals]
        self._out_bool_vrs = [self.variables[n].valueReference for n in bools]

    # --- naming ----------------------------------------------------------------------------------
    def variable(self, name: str):
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"instance {self.name!r} ({self.fmu_path.name}) has no variable {name!r}") from None

    def vr(self, name: str) -> int:
        return self.variable(name).valueReference

    def is_input(self, name: str) -> bool:
        return self.variable(name).causality == "input"

    # --- lifecycle -------------------------------------------------------------------------------
    def _on_log(self, env, instance, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(f"[{_STATUS[status] if 0 <= status < 6 else status}] {text}")
        del self.messages[:-50]

    @property
    def time_s(self) -> float:
        """The simulation time of the latest doStep (before the first: the start time), for messages."""
        return self._main.time_s if self._main is not None else self._start_s

    def _call(self, function: str, fn, *args):
        try:
            return fn(*args)
        except FMICallException as err:
            self._raise(function, err.status)
        except OSError as err:  # the library itself crashed or could not load
            raise SimulationError(self.name, function, "fatal", self.time_s, str(err)) from None

    def instantiate(self, start_time_s: float, stop_time_s: float | None, parameters: dict) -> None:
        """Instantiate (or, for an instance kept by `release`, reset), set the parameters by name and run
        the initialization."""
        self._start_s = start_time_s
        self._unbind()
        self.messages.clear()  # a run's errors name its own messages, never those of the run before on this instance
        if self._fmu is not None:  # kept from an earlier run: a reset brings back the start values
            try:
                self._call(f"fmi{self.fmi}Reset", self._fmu.reset)
            except SimulationError:
                self.close()  # an instance that cannot reset (after a fatal status) is replaced
        if self._fmu is None:
            fmu = self._new_fmu()
            try:
                self._instantiate(fmu)
            except Exception as err:
                function = "fmi3InstantiateCoSimulation" if self.fmi == 3 else "fmi2Instantiate"
                raise SimulationError(self.name, function, "error", start_time_s, str(err)) from None
            self._fmu = fmu
        self._failed = False
        self._enter_initialization(start_time_s, stop_time_s)
        for name, value in parameters.items():
            self.set_value(name, value)
        self._call(f"fmi{self.fmi}ExitInitializationMode", self._fmu.exitInitializationMode)
        self._initialized = True
        self._bind_hot_path()

    # --- what FMI 2.0 and 3.0 do differently (Fmi3Slave overrides these) ---------------------------------
    def _new_fmu(self):
        return FMU2Slave(guid=self.model.guid, unzipDirectory=str(self.unzip_dir),
                         modelIdentifier=self.model.coSimulation.modelIdentifier, instanceName=self.name)

    def _instantiate(self, fmu) -> None:
        fmu.instantiate(callbacks=self._callbacks, loggingOn=True)

    def _enter_initialization(self, start_time_s: float, stop_time_s: float | None) -> None:
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, start_time_s, stop_time_s)
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def _bind_hot_path(self) -> None:
        """The per-step calls (hosmc.master.calls): compiled, or ctypes, straight to the FMU's functions.

        fmpy's wrapper around each FMI call (logging hooks, argument conversion) costs more than the
        FMU's own work here; these keep its checks where they matter: any status but fmi2OK raises
        the same SimulationError as before.
        """
        python_fmu = (self.model.generationTool or "").startswith("PythonFMU")
        fmu = self._fmu
        self._bind = lambda inputs, reals=(), bools=(): calls.binding(
            fmu.dll, fmu.component, inputs, reals, bools, not python_fmu, self._raise, self.calls_kind)
        self._main = self._bind((), self._out_real_vrs, self._out_bool_vrs)
        self._main.time_s = self._start_s

    def _raise(self, function: str, status: int) -> None:
        """The SimulationError of a failed call, with the FMU's last messages as its detail."""
        label = _STATUS[status] if 0 <= status < 6 else str(status)
        self._failed = self._failed or status >= 3
        detail = " | ".join(m for m in self.messages[-3:] if not m.startswith("[ok]"))
        raise SimulationError(self.name, function, label, self.time_s, detail) from None

    def set_value(self, name: str, value) -> None:
        """Set one variable by name, with the setter its type needs."""
        var = self.variable(name)
        setter = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger, "Enumeration": self._fmu.setInteger,
                  "Boolean": self._fmu.setBoolean, "String": self._fmu.setString}[var.type]
        if var.type in ("Integer", "Enumeration"):
            value = int(value)
        self._call(f"fmi2Set{var.type}({name})", setter, [var.valueReference], [value])

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        key = tuple(vrs)
        send = self._senders.get(key)
        if send is None:
            send = self._senders[key] = self.input_sender(key)
        send(values)

    def input_sender(self, vrs: Sequence[int]):
        """send(values): fmi2SetReal of these value references (valid until the next instantiate)."""
        if self._bind is None:
            self._raise_unbound("SetFloat64" if self.fmi == 3 else "SetReal")
        return self._bind(vrs).send

    def per_step_calls(self):
        """(step(t, h), read()): the bound calls of the current instance, which the Execution's loop calls."""
        if self._main is None:
            self._raise_unbound("DoStep")
        return self._main.step, self._main.read

    def step(self, t: float, h: float) -> None:
        if self._main is None:
            self._raise_unbound("DoStep")
        self._main.step(t, h)

    def read(self) -> tuple[float, ...]:
        """Every output, Real ones first then Boolean ones (as 0.0 / 1.0), in the order of `outputs`."""
        if self._main is None:
            self._raise_unbound("GetFloat64" if self.fmi == 3 else "GetReal")
        return self._main.read()

    def _raise_unbound(self, function: str) -> None:
        raise SimulationError(self.name, f"fmi{self.fmi}{function}", "error", self.time_s,
                              "the instance is not initialised (or already closed)")

    def _unbind(self) -> None:
        """Forget the per-step calls (they hold the component's address, which is about to go)."""
        self._main, self._senders, self._bind = None, {}, None

    # the FMU-state calls: (FMI function for messages, fmpy method); Fmi3Slave has FMI 3.0's
    STATE_CALLS = {"get": ("fmi2GetFMUstate", "getFMUstate"), "set": ("fmi2SetFMUstate", "setFMUstate"),
                   "serialize": ("fmi2SerializeFMUstate", "serializeFMUstate"),
                   "deserialize": ("fmi2DeSerializeFMUstate", "deSerializeFMUstate"),
                   "free": ("fmi2FreeFMUstate", "freeFMUstate")}

    def _state_call(self, what: str, *args):
        function, method = self.STATE_CALLS[what]
        return self._call(function, getattr(self._fmu, method), *args)

    def get_state(self):
        return self._state_call("get")

    def set_state(self, state) -> None:
        self._state_call("set", state)

    def serialize_state(self, state) -> bytes:
        return bytes(self._state_call("serialize", state))

    def deserialize_state(self, data: bytes):
        return self._state_call("deserialize", data)

    def free_state(self, state) -> None:
        self._state_call("free", state)

    def release(self) -> None:
        """End the run but keep the instance for the next one (see `instantiate`); never raises."""
        if self._fmu is not None and self._initialized and not self._failed:  # after an error: reset only
            try:
                self._fmu.terminate()
            except Exception:
                self.close()
        self._initialized = False

    def close(self) -> None:
        """Terminate (if initialised), free the instance and unload the library; never raises."""
        self._unbind()
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            if self._initialized and not self._failed:
                try:
                    fmu.terminate()
                except Exception:
                    pass
            try:
                fmu.freeInstance()  # fmpy also unloads the shared library here
            except Exception:
                pass
        self._initialized = False

    def remove_files(self) -> None:
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
