"""The FMI 3.0 front's error paths, called through fmpy's FMU3Slave in a process of their own (a crash shows as
a signal to the test that runs this). Prints one JSON object: for every case its status (or "NULL" for a
failed instantiation) and the messages the FMU logged.

usage: python tests/fmi3_probe.py CONTROLLER_FMU WORK_DIR
"""
from __future__ import annotations

import ctypes
import json
import math
import shutil
import sys
import zipfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback

fmu, work = Path(sys.argv[1]), Path(sys.argv[2])
md = read_model_description(str(fmu))
vr = {v.name: v.valueReference for v in md.modelVariables}
folder = work / "unpacked"
zipfile.ZipFile(fmu).extractall(folder)
messages: list[str] = []
results: dict[str, object] = {}


def log(env, status, category, message):
    messages.append(f"[{status}] {message.decode()}")


def instance(token=None, unzip=folder, **kwargs):
    slave = FMU3Slave(guid=token or md.guid, unzipDirectory=str(unzip), modelIdentifier="ArbfnnHosmc",
                      instanceName="probe")
    slave.instantiate(loggingOn=False, logMessage=log, **kwargs)
    return slave


def case(name, call):
    """Run call(); record its status (0 when it returned) and the messages logged meanwhile."""
    del messages[:]
    try:
        value = call()
        results[name] = {"status": 0, "value": value, "messages": list(messages)}
    except FMICallException as err:
        results[name] = {"status": err.status, "messages": list(messages)}
    except Exception as err:  # a failed instantiation (NULL)
        results[name] = {"status": "NULL", "error": str(err), "messages": list(messages)}


case("wrong token", lambda: instance(token="{not-this-fmu}"))
case("event mode asked", lambda: instance(eventModeUsed=True))
literal = work / "a%20b"  # a folder whose name holds a percent sign: FMI 3.0 passes a path, taken as it is
shutil.copytree(folder, literal)
case("percent in the path", lambda: (instance(unzip=literal).freeInstance(), "ok")[1])
empty = work / "no_module"
shutil.copytree(folder, empty)
for f in (empty / "resources").glob("ArbfnnHosmc_*.py"):
    f.unlink()


def instantiated_and_freed(**kwargs) -> str:
    """A native FMU instantiates where the Python one is refused: then it is freed again, and said so."""
    instance(**kwargs).freeInstance()
    return "instantiated"


case("resources without the slave", lambda: instantiated_and_freed(unzip=empty))



def fresh(stage: str) -> FMU3Slave:
    """An instance in Instantiated, Initialization Mode or Step Mode (x set, one step taken)."""
    slave = instance()
    if stage != "instantiated":
        slave.enterInitializationMode(None, 0.25, 10.0)
    if stage == "step":
        slave.exitInitializationMode()
        slave.setFloat64([vr["x"]], [0.1, -0.2])
        slave.doStep(0.25, 1e-3)
    return slave


def refused_then(name: str, stage: str, call) -> None:
    """A refused call in a fresh instance, then what a step says (an fmi3Error leads to Terminated)."""
    slave = fresh(stage)
    case(name, lambda: call(slave))
    case(f"{name}: then", lambda: slave.doStep(0.251, 1e-3))
    slave.freeInstance()


refused_then("doStep before initialization", "instantiated", lambda s: s.doStep(0.0, 1e-3))
refused_then("law as Int32", "initialization", lambda s: s.setInt32([vr["law"]], [2]))
refused_then("r as Int64", "initialization", lambda s: s.setInt64([vr["r"]], [3]))
refused_then("x with one value", "step", lambda s: s.setFloat64([vr["x"]], [0.1]))
refused_then("set time", "step", lambda s: s.setFloat64([vr["time"]], [1.0]))
refused_then("Float32", "step", lambda s: s.setFloat32([vr["u"]], [1.0]))
refused_then("enter event mode", "step", lambda s: s.enterEventMode())
refused_then("crafted state", "step", lambda s: s.deserializeFMUState(b'{"params": 1e999}'))
refused_then("fixed parameter while stepping", "step", lambda s: s.setInt64([vr["law"]], [2]))

s = fresh("instantiated")
case("time in Instantiated", lambda: s.getFloat64([vr["time"]]))
case("law in Instantiated", lambda: s.getInt64([vr["law"]]))
s.enterInitializationMode(None, 0.25, 10.0)
case("law as Int64", lambda: s.setInt64([vr["law"]], [2]))
case("law read back", lambda: s.getInt64([vr["law"]]))
case("exitInitializationMode", lambda: s.exitInitializationMode())
case("x whole", lambda: s.setFloat64([vr["x"]], [0.1, -0.2]))
case("x read back", lambda: s.getFloat64([vr["x"]], 2))
case("x and u together", lambda: s.getFloat64([vr["x"], vr["u"]], 3))
case("a step", lambda: s.doStep(0.25, 1e-3))
case("time after the step", lambda: s.getFloat64([vr["time"]]))



def canaried(vrs: list, n_values: int) -> dict:
    """fmi3GetFloat64, in an instance of its own, into an array of 4 doubles of which only n_values may be
    written: the rest are canaries."""
    other = fresh("step")
    values = (ctypes.c_double * 4)(*([-7.5] * 4))
    refs = (ctypes.c_uint32 * len(vrs))(*vrs)
    try:
        status = other.fmi3GetFloat64(other.component, refs, len(vrs), values, n_values)
    except FMICallException as err:
        status = err.status
    other.freeInstance()
    return {"status": status, "untouched": [v == -7.5 for v in list(values)[n_values:]], "first": values[0]}


for name, (vrs, n_values) in {"time x3, nValues 1": ([vr["time"]] * 3, 1), "time, nValues 0": ([vr["time"]], 0),
                              "time and x, nValues 2": ([vr["time"], vr["x"]], 2),
                              "time and x, nValues 3": ([vr["time"], vr["x"]], 3)}.items():
    results[f"canary: {name}"] = canaried(vrs, n_values)
state = s.getFMUState()
size = ctypes.c_size_t()
s.fmi3SerializedFMUStateSize(s.component, state, ctypes.byref(size))
short = (ctypes.c_uint8 * size.value)()
case("serialize into a short buffer", lambda: s.fmi3SerializeFMUState(s.component, state, short, size.value - 1))
case("restore after the short buffer", lambda: s.setFMUState(state))
case("NaN input", lambda: s.setFloat64([vr["x"]], [math.nan, 0.0]))
case("step with NaN", lambda: s.doStep(0.251, 1e-3))
case("step in Terminated", lambda: s.doStep(0.251, 1e-3))
case("get in Terminated", lambda: s.getFloat64([vr["u"]]))
case("restore after the error", lambda: s.setFMUState(state))
case("input fixed", lambda: s.setFloat64([vr["x"]], [0.1, -0.2]))
case("step after the restore", lambda: s.doStep(0.251, 1e-3))
case("terminate", lambda: s.terminate())
case("step after terminate", lambda: s.doStep(0.252, 1e-3))
case("reset", lambda: s.reset())
case("law after reset", lambda: s.getInt64([vr["law"]]))
component = s.component
s.fmi3FreeInstance(component)  # the library stays loaded: the stale pointer is asked once more
case("a freed instance", lambda: s.fmi3DoStep(component, 0.0, 1e-3, True, ctypes.byref(ctypes.c_bool()),
                                              ctypes.byref(ctypes.c_bool()), ctypes.byref(ctypes.c_bool()),
                                              ctypes.byref(ctypes.c_double())))

s = fresh("initialization")
case("law out of range", lambda: s.setInt64([vr["law"]], [99]))
case("exit with law out of range", lambda: s.exitInitializationMode())
s.freeInstance()
case("model exchange", lambda: FMU3Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="ArbfnnHosmc",
                                         instanceName="probe").fmi3InstantiateModelExchange(
    b"probe", md.guid.encode(), (str(folder / "resources") + "/").encode(), False, False, None,
    fmi3LogMessageCallback(log)) or "NULL")
print(json.dumps(results))
