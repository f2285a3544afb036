"""From a Scenario to a finished run: resolve (and if needed build) the FMUs, wire an Execution, run it."""
from __future__ import annotations

import atexit
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

from hosmc.builder.package import CONTROLLER, build_controller, build_plant, is_current
from hosmc.builder.unpack import safe_extract
from hosmc.config.catalog import BUILTIN_FMUS
from hosmc.config.scenario import Scenario, did_you_mean, is_controller
from hosmc.errors import ScenarioError
from hosmc.master.algorithms import ALGORITHMS
from hosmc.master.execution import Connection, Execution, RunResult
from hosmc.master.manipulators import InputSignal, ParameterChange, ReferenceGenerator, SensorNoise
from hosmc.master.observers import ProgressDisplay, Recorder
from hosmc.master.slave import major_version, open_slave
from hosmc.progress import say
from hosmc.studies.metrics import REFERENCE_COLUMN

_extracted: dict[tuple[str, float], Path] = {}
_cache_root: Path | None = None


def controller_order(fmu: Path) -> int | None:
    """The system order n a controller FMU was built for (its x[1..n] inputs, or FMI 3.0's array x[n]), or
    None if it is not one."""
    from fmpy import read_model_description

    try:
        inputs = [v for v in read_model_description(str(fmu)).modelVariables if v.causality == "input"]
    except Exception:  # not readable: the caller rebuilds it
        return None
    array = next((v for v in inputs if v.name == "x" and v.dimensions), None)
    if array is not None:
        return int(array.dimensions[0].start)
    names = {v.name for v in inputs}
    n = 0
    while f"x[{n + 1}]" in names:
        n += 1
    return n or None


def builtin_fmu_path(fmu_dir: Path, name: str, n: int | None, enumerations: bool = True,
                     fmi: int | None = None) -> Path:
    """Where a built-in FMU lives in fmu_dir (built there on first use, rebuilt when its sources changed).
    The controller for n = 2 is at the top, other orders in nN/; `enumerations=False` (libcosim, which drops
    FMI 2.0 Enumerations) is the build whose `law` is an Integer, in integer_law/; FMI 3.0 builds are in fmi3/
    (the same layout below it)."""
    fmu_dir = Path(fmu_dir)
    fmi = fmi or 2
    if fmi == 3:
        fmu_dir = fmu_dir / "fmi3"
    if name == CONTROLLER:
        n = n or 2
        folder = fmu_dir if enumerations else fmu_dir / "integer_law"
        path = folder / f"{CONTROLLER}.fmu" if n == 2 else folder / f"n{n}" / f"{CONTROLLER}.fmu"
        built_for = controller_order(path) if path.exists() else None
        if built_for is not None and built_for != n:  # never replaced by a build for another order
            raise ScenarioError(str(path), "n", f"this controller FMU is built for n = {built_for} and the scenario "
                                f"needs n = {n}: it is not rebuilt over (use another --fmu-dir, or `hosmc build "
                                f"--n {n}` there)")
        if not is_current(path, n, enumerations, fmi):
            say(f"building {path} (n = {n}, FMI {fmi}.0; once, until its sources change)")
            build_controller(path.parent, n, enumerations, fmi)
        return path
    path = fmu_dir / f"{name}.fmu"
    if not is_current(path, fmi=fmi):
        say(f"building {path} (FMI {fmi}.0; once, until its sources change)")
        build_plant(fmu_dir, name, fmi)
    return path


def _type_problem(declared: str, value) -> str | None:
    """Why a scenario value does not fit an FMU variable's type exactly (no bool for a number, no 2.9 for an
    Integer), or None."""
    if declared == "Boolean":
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"must be a number, got {value!r}"
    if declared in ("Integer", "Enumeration") and not isinstance(value, int):
        return f"must be an integer, got {value!r}"
    return None


def _item_value(variable, name: str) -> int | None:
    """The value of the Enumeration item of a variable's type called `name` (case-insensitive), or None."""
    items = getattr(getattr(variable, "declaredType", None), "items", None) or ()
    return next((int(item.value) for item in items if item.name.lower() == name.strip().lower()), None)


def with_item_values(scenario: Scenario, variables: dict[str, dict]) -> Scenario:
    """The scenario with every parameter given as the name of an Enumeration item (law = "PID") given its
    value instead, as the FMUs' model descriptions declare them (`variables`: instance: {name: variable}).
    A name that is no item of that variable's type is a ScenarioError naming the key and the items."""
    specs = []
    for spec in scenario.fmus:
        values = dict(spec.parameters)
        for pname, value in spec.parameters.items():
            var = variables[spec.name].get(pname)
            if not isinstance(value, str) or var is None or var.causality != "parameter":
                continue  # no such parameter, or not a name: scenario_problems says why
            number = _item_value(var, value)
            items = getattr(getattr(var, "declaredType", None), "items", None) or ()
            if number is None:
                choices = ", ".join(f"{item.value} = {item.name!r}" for item in items)
                raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.parameters.{pname}",
                                    f"no {pname} {value!r}: one of {choices}" if choices else
                                    f"must be a number, got {value!r} ({pname} is a {var.type}, with no named items)")
            values[pname] = number
        specs.append(replace(spec, parameters=values))
    return replace(scenario, fmus=tuple(specs))


def with_items_of(scenario: Scenario, fmu_dir: Path) -> Scenario:
    """with_item_values read from the scenario's FMUs (the built-in ones built where needed): for the callers
    that hand the values to another tool (the SSP export, the libcosim engine) rather than to our master."""
    from hosmc.master.slave import named_variables

    return with_item_values(scenario, {name: named_variables(path) for name, path in fmu_paths(scenario, fmu_dir)
                                       .items()})


def fmu_paths(scenario: Scenario, fmu_dir: Path, enumerations: bool = True) -> dict[str, Path]:
    """The FMU of every instance (built-in ones built when not current); `enumerations=False`: the builds
    for libcosim (builtin_fmu_path)."""
    paths = {}
    for spec in scenario.fmus:
        path = builtin_fmu_path(fmu_dir, spec.fmu, spec.n, enumerations, spec.fmi) if spec.fmu in BUILTIN_FMUS \
            else Path(spec.fmu)
        key = f"system.fmus.{spec.name}.fmu"
        if not path.exists():
            raise ScenarioError(scenario.path, key, f"no such file {path}")
        if not path.is_file() or not zipfile.is_zipfile(path):
            raise ScenarioError(scenario.path, key, f"{path} is not an FMU (not a zip archive, or a cut one)")
        if spec.fmi is not None and spec.fmu not in BUILTIN_FMUS:
            found = fmi_version(path)
            if found != spec.fmi:
                raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.fmi", f"is {spec.fmi}, but {path.name} "
                                    f"is an FMI {found} FMU (leave the key out to take the file as it is)")
        paths[spec.name] = path
    return paths


def fmi_version(fmu: Path) -> int | None:
    """The FMI version an FMU's model description declares (None when it cannot be read)."""
    from fmpy import read_model_description

    try:
        return major_version(read_model_description(str(fmu)))
    except Exception:  # not an FMU fmpy can read: the load says why
        return None


def _remove_at_exit(folder: Path) -> None:
    """The extraction folder goes at exit; a Ctrl-C that lands here leaves it to the OS, without a traceback."""
    try:
        shutil.rmtree(folder, ignore_errors=True)
    except KeyboardInterrupt:
        pass


def extracted(path: Path) -> Path:
    """One extraction per FMU file (and version of it) per process, removed at exit."""
    global _cache_root
    key = (str(Path(path).resolve()), Path(path).stat().st_mtime)
    if key not in _extracted:
        if _cache_root is None:
            _cache_root = Path(tempfile.mkdtemp(prefix="hosmc_fmus_"))
            atexit.register(_remove_at_exit, _cache_root)
        _extracted[key] = safe_extract(Path(path), _cache_root / str(len(_extracted)))
    return _extracted[key]


def _connection_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """The connections whose ends the FMUs do not have."""
    problems = []
    for i, (source, target) in enumerate(scenario.connections):
        for key, qualified in (("from", source), ("to", target)):
            inst, _, var = qualified.partition(".")
            if var not in by_name[inst].variables:
                problems.append(ScenarioError(scenario.path, f"system.connections[{i}].{key}",
                                              f"{inst} ({paths[inst].name}) has no variable {var!r}"))
    return problems


def _column_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """Recorded columns (run.record, the metrics') that are no output or input of their FMU."""
    problems = []
    columns = [(f"run.record[{i}]", name) for i, name in enumerate(scenario.run.record or ())] + \
        [("metrics.output", scenario.metrics.output), ("metrics.control", scenario.metrics.control)]
    for key, qualified in columns:  # recorded columns are outputs, and inputs the master sets
        inst, _, var = qualified.partition(".")
        if qualified == REFERENCE_COLUMN and key.startswith("metrics"):
            continue
        if not qualified and key.startswith("metrics"):
            problems.append(ScenarioError(scenario.path, key, "is not given, and no controller's x[1] is connected to "
                            "take it from: say which columns the metrics score, [metrics] output = "
                            "\"instance.output\" and control = \"instance.input_or_output\""))
            continue
        found = by_name[inst].variables.get(var) if inst in by_name else None
        if found is None or found.causality not in ("output", "input"):
            problems.append(ScenarioError(scenario.path, key, f"{qualified!r} is not a column a run records: "
                            f"{paths[inst].name if inst in by_name else inst} has no output or input {var!r}"))
    return problems


def _event_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """Disturbance and noise targets that are no Real input, a reference target without yd[1]."""
    problems = []
    targets = [(f"events.disturbances[{i}].target", d.target) for i, d in enumerate(scenario.disturbances)] + \
        [(f"events.noise[{i}].target", n.target) for i, n in enumerate(scenario.noise)]
    for key, qualified in targets:
        inst, _, var = qualified.partition(".")
        found = by_name[inst].variables.get(var)
        if found is None or found.causality != "input" or found.type != "Real":
            problems.append(ScenarioError(scenario.path, key, f"{paths[inst].name} has no Real input {var!r}"))
    if scenario.reference is not None and reference_width(by_name[scenario.reference.target]) == 0:
        problems.append(ScenarioError(scenario.path, "events.reference.target",
                                      f"{scenario.reference.target} has no yd[1] input"))
    return problems


def _change_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """Parameter changes whose target is no parameter or input, or a parameter FMI 2.0 keeps fixed."""
    problems = []
    for i, c in enumerate(scenario.parameter_changes):
        inst, _, pname = c.target.partition(".")
        var, key = by_name[inst].variables.get(pname), f"events.parameter_changes[{i}].target"
        if var is None or var.causality not in ("parameter", "input"):
            problems.append(ScenarioError(scenario.path, key, f"{paths[inst].name} has no parameter {pname!r}"))
        elif var.causality == "parameter" and var.variability != "tunable":
            problems.append(ScenarioError(scenario.path, key, f"{pname} of {inst} ({paths[inst].name}) is a "
                            f"{var.variability} parameter: FMI 2.0 lets only tunable parameters change during a run"))
    return problems


def _unit(variable) -> str:
    """The unit a variable declares (its own, or its type's), "" for none."""
    return getattr(variable, "unit", None) or getattr(getattr(variable, "declaredType", None), "unit", None) or ""


def _wiring_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """Every input a controller needs is driven unless `system.unconnected` lists it: its measurements x[1..n]
    (connected, or disturbed) and its reference yd[1..n+1] (connected, or [events.reference]). The two ends of
    a connection declare the same unit where both declare one (the controller declares none: it is
    unit-free), unless the connection says `units_differ = true`."""
    problems = []
    driven = {target for _, target in scenario.connections} | {d.target for d in scenario.disturbances}
    for spec in scenario.fmus:
        if not is_controller(spec.fmu):
            continue
        referenced = scenario.reference is not None and scenario.reference.target == spec.name
        for name, var in by_name[spec.name].variables.items():
            qualified = f"{spec.name}.{name}"
            if var.causality != "input" or qualified in driven or qualified in scenario.unconnected:
                continue
            if name.startswith("x["):
                problems.append(ScenarioError(scenario.path, "system.connections", f"{qualified} (a measured "
                                f"state the law needs) is not connected: connect it, or list it in "
                                f"system.unconnected = [\"{qualified}\"] to run with it held at its start value"))
            elif name.startswith("yd[") and not referenced:
                problems.append(ScenarioError(scenario.path, "events.reference", f"{qualified} (the reference "
                                f"the law tracks) is neither connected nor given by [events.reference] (target = "
                                f"\"{spec.name}\"): give one, or list it in system.unconnected to track 0"))
    for i, (source, target) in enumerate(scenario.connections):
        (si, _, sv), (ti, _, tv) = source.partition("."), target.partition(".")
        a, b = _unit(by_name[si].variables.get(sv)), _unit(by_name[ti].variables.get(tv))
        if a and b and a != b and (source, target) not in scenario.units_differ:
            problems.append(ScenarioError(scenario.path, f"system.connections[{i}]", f"{source} is in {a} and "
                            f"{target} in {b}: connect quantities of one unit, or say `units_differ = true` in "
                            "this connection if the conversion is meant"))
    return problems


def _parameter_problems(scenario: Scenario, by_name: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """The start values that name no parameter of their FMU, or do not fit its type."""
    problems = []
    for spec in scenario.fmus:
        for pname, value in spec.parameters.items():
            var, key = by_name[spec.name].variables.get(pname), f"system.fmus.{spec.name}.parameters.{pname}"
            if var is None or var.causality != "parameter":
                problems.append(ScenarioError(scenario.path, key, _no_parameter(spec, pname, by_name, paths)))
                continue
            problem = _type_problem(var.type, value)
            if problem:
                problems.append(ScenarioError(scenario.path, key, f"{problem} ({paths[spec.name].name} declares "
                                                                  f"{pname} {var.type})"))
    return problems


def _no_parameter(spec, pname: str, by_name: dict, paths: dict[str, Path]) -> str:
    """Why an FMU has no such parameter, with the nearest names and where to see them all."""
    fmu = paths[spec.name].name
    if pname == "n" and spec.fmu == CONTROLLER:
        return (f"n, the system order, is a build argument of {fmu}, not a parameter: set `n = N` in the "
                f"scenario's [system.fmus.{spec.name}] table (or `hosmc build --n N`)")
    names = [name for name, v in by_name[spec.name].variables.items() if v.causality == "parameter"]
    listing = spec.fmu if spec.fmu in BUILTIN_FMUS else str(paths[spec.name])
    return f"{fmu} has no parameter {pname!r}{did_you_mean(pname, names)} (`hosmc params {listing}` lists them)"


def scenario_problems(scenario: Scenario, slaves: dict, paths: dict[str, Path]) -> list[ScenarioError]:
    """Every problem of a scenario against its loaded FMUs (slaves by instance name), in the order of the
    file's sections; empty when the scenario can run. No FMU code runs."""
    checks = (_connection_problems, _parameter_problems, _column_problems, _event_problems, _change_problems,
              _wiring_problems)
    return [problem for check in checks for problem in check(scenario, slaves, paths)]


def reference_width(slave) -> int:
    """How many reference inputs yd[1..] an instance has (y_d and its derivatives)."""
    count = 0
    while f"yd[{count + 1}]" in slave.variables:
        count += 1
    return count


def _load_slaves(scenario: Scenario, paths: dict[str, Path], slave_cache: dict | None, calls_kind) -> list:
    """One Slave per instance (its model description read, no FMU code run); with `slave_cache`, reused."""
    def load(spec):
        try:
            return open_slave(spec.name, paths[spec.name], extracted(paths[spec.name]), calls_kind)
        except ScenarioError:
            raise
        except Exception as err:  # a broken archive or model description: named, not a traceback
            raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.fmu",
                                f"{paths[spec.name]} cannot be loaded: {type(err).__name__}: {err}") from None

    if slave_cache is None:
        return [load(spec) for spec in scenario.fmus]
    for spec in scenario.fmus:
        key = (spec.name, str(paths[spec.name]))
        if key not in slave_cache:
            slave_cache[key] = load(spec)
    return [slave_cache[(spec.name, str(paths[spec.name]))] for spec in scenario.fmus]


def _add_events(execution: Execution, scenario: Scenario, by_name: dict) -> dict:
    """The scenario's reference, disturbances, noise and parameter changes as manipulators; the signal
    columns they add to the rows."""
    signals = {}
    if scenario.reference is not None:
        target = by_name[scenario.reference.target]
        reference = ReferenceGenerator(target.name, scenario.reference.signal, reference_width(target))
        execution.add_manipulator(reference)
        signals[REFERENCE_COLUMN] = reference.value
    else:
        signals[REFERENCE_COLUMN] = lambda t: 0.0
    for d in scenario.disturbances:
        execution.add_manipulator(InputSignal(d.target, d.signal))
    for nz in scenario.noise:
        execution.add_manipulator(SensorNoise(nz.target, nz.std, nz.seed))
    for c in scenario.parameter_changes:
        execution.add_manipulator(ParameterChange(c.target, c.time_s, c.value))
    return signals


def build_execution(scenario: Scenario, paths: dict[str, Path], progress: bool = False,
                    slave_cache: dict | None = None, sink=None, calls_kind=None, taps=()) -> tuple[Execution, Recorder]:
    """The Execution (with its instances' start values) and the Recorder that a scenario describes; the first
    of `scenario_problems` raised. With `slave_cache`, instances are taken from it (and put in it) to be
    reused across runs; with `sink` (results.CsvStream) the rows are streamed to it, and shown to `taps`."""
    slaves = _load_slaves(scenario, paths, slave_cache, calls_kind)
    by_name = {s.name: s for s in slaves}
    try:
        scenario = with_item_values(scenario, {s.name: s.variables for s in slaves})
    except ScenarioError as err:
        raise scenario.refusal(err) from None
    problems = scenario_problems(scenario, by_name, paths)
    if problems:
        raise scenario.refusal(problems[0])
    run = scenario.run
    record = None if run.record is None else set(run.record) | {scenario.metrics.output, scenario.metrics.control}
    execution = Execution(slaves, [Connection(s, t) for s, t in scenario.connections],
                          ALGORITHMS[run.algorithm](run.order), run.step_size_s, run.start_time_s, run.decimation,
                          name=scenario.name, record=record)
    execution.start_values = {spec.name: dict(spec.parameters) for spec in scenario.fmus}
    recorder = Recorder(_add_events(execution, scenario, by_name), sink=sink, taps=taps)
    execution.add_recorder(recorder)
    if progress:
        execution.add_observer(ProgressDisplay(run.horizon_s))
    return execution, recorder


@dataclass
class PreparedRun:
    """A run checked and wired, before its first FMU call."""

    scenario: Scenario
    execution: Execution
    recorder: Recorder
    keep_instances: bool

    def stream_to(self, sink, taps=()) -> None:
        """Stream the rows to `sink` (results.CsvStream), showing each block to `taps`, instead of keeping them."""
        self.recorder.sink = sink
        self.recorder.taps = list(taps)


def prepare_run(scenario: Scenario, fmu_dir: Path, progress: bool = False, timing: bool = False,
                pacer=None, slave_cache: dict | None = None, sink=None, calls_kind=None) -> PreparedRun:
    """Everything up to the first FMU call: the FMUs located (and built), their model descriptions read and
    every reference of the scenario checked against them (ScenarioError naming the key). No FMU code has run.
    `calls_kind`: the per-step binding class of every Slave (default: the compiled one)."""
    execution, recorder = build_execution(scenario, fmu_paths(scenario, fmu_dir), progress, slave_cache, sink,
                                          calls_kind)
    execution.timing = timing or pacer is not None
    if pacer is not None:
        execution.add_observer(pacer)
    try:
        execution.wire()
    except KeyError as err:
        raise ScenarioError(scenario.path, "system.connections / events", str(err.args[0])) from None
    return PreparedRun(scenario, execution, recorder, slave_cache is not None)


def run_prepared(prepared: PreparedRun) -> RunResult:
    """Run what `prepare_run` made; a failure midway is in the result, with the rows recorded so far."""
    run = prepared.scenario.run
    result = prepared.execution.run(run.start_time_s + run.horizon_s, keep_instances=prepared.keep_instances)
    if prepared.recorder.sink is not None:
        prepared.recorder.flush()  # the rows not yet written, a failed run's included
        result.frame = prepared.recorder.to_pandas()
    return result


def run_scenario(scenario: Scenario, fmu_dir: Path, progress: bool = False, timing: bool = False,
                 pacer=None, slave_cache: dict | None = None, sink=None, calls_kind=None) -> RunResult:
    """Run a scenario in the fmpy master; a failure midway is in the result, with the rows recorded so far.
    `pacer` (a RealTimePacer) paces the steps to the wall clock; `timing` keeps every doStep's duration;
    with `sink` (results.CsvStream) every row goes to it and the result's frame is empty."""
    return run_prepared(prepare_run(scenario, fmu_dir, progress, timing, pacer, slave_cache, sink, calls_kind))


def column_units(prepared: PreparedRun) -> dict[str, str]:
    """The unit of every result column, from the FMUs' model descriptions ("" where they declare none)."""
    execution = prepared.execution
    units = {"time": "s"}
    for column in execution.output_columns() + execution.input_columns():
        inst, _, name = column.partition(".")
        slave = execution.by_name[inst].slave
        units[column] = getattr(slave.variables.get(name), "unit", None) or ""
    units.update({column: "" for column in prepared.recorder.signals})
    if prepared.scenario.reference is not None:  # the reference is in the unit of the output it is for
        units[REFERENCE_COLUMN] = units.get(prepared.scenario.metrics.output, "")
    return units


def real_time_report(pacer, result: RunResult) -> dict:
    """Overruns and the doStep latency percentiles (microseconds) of every instance."""
    import numpy as np

    def percentiles(samples):
        if not samples:
            return {}
        us = np.asarray(samples) * 1e6
        return {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)),
                "p99.9": float(np.percentile(us, 99.9)), "max": float(us.max())}

    per_instance = {name: percentiles(times) for name, times in result.step_times_s.items()}
    return {"factor": pacer.factor, "overruns": pacer.overruns,
            "max_lateness_us": max(pacer.lateness_s, default=0.0) * 1e6,
            "do_step_us": per_instance.get("controller", next(iter(per_instance.values()), {})),
            "do_step_us_per_instance": per_instance}


def metrics_columns(m) -> dict:
    """What metrics.json says of the metrics' columns (what `hosmc metrics FILE` reads back)."""
    return {"output": m.output, "control": m.control, "settle_band": m.settle_band,
            **({"step": list(m.step)} if m.step is not None else {})}


@dataclass
class WrittenRun:
    """A run committed to its folder: result.csv and metrics.json (`summary`), and what the run returned."""

    out: Path
    summary: dict
    rows: int
    result: RunResult


def write_run(prepared: PreparedRun, out: Path, fmu_dir: Path | None = None, engine: str = "fmpy",
              pacer=None) -> WrittenRun:
    """Run a prepared scenario into `out`: rows streamed to disk as they are made, the metrics and the fall
    verdict computed as they stream by (nothing read back), then result.csv and metrics.json committed
    together (results.commit). A run that stops midway is committed too, with its error. OSError when the
    results cannot be written (the partial file removed, earlier results kept). `engine="libcosim"` runs the
    exported SSP in libcosim instead (the checks of `prepare_run` done all the same)."""
    from hosmc.results import PARTIAL, CsvStream, commit, write_frame
    from hosmc.studies.metrics import FlagTap, MetricsTap, scored

    scenario, m = prepared.scenario, prepared.scenario.metrics
    out = Path(out)
    metrics, flags, sink = MetricsTap.of(m), FlagTap(), None
    try:
        if engine == "libcosim":
            from hosmc.interop.libcosim import run_libcosim

            frame = run_libcosim(scenario, fmu_dir)
            result = RunResult(frame, steps=len(frame) - 1)
            rows = len(frame)
        else:
            sink = CsvStream(out / PARTIAL)
            prepared.stream_to(sink, taps=(metrics, flags))
            result = run_prepared(prepared)
            sink.close()
            rows = sink.rows
        summary = {"scenario": scenario.name, "completed": result.completed, "steps": result.steps,
                   "step_size_s": scenario.run.step_size_s, "horizon_s": scenario.run.horizon_s,
                   "wall_time_s": result.wall_time_s, "metrics": {},
                   "metrics_columns": metrics_columns(m)}
        if not result.completed:
            summary["error"] = str(result.failure) or type(result.failure).__name__
            summary["stopped_at_s"] = result.stopped_at_s
        try:
            if sink is None:
                summary["metrics"] = scored(result.frame, m) if rows > 1 else {}
            else:
                summary["metrics"] = metrics.result()
        except KeyError as err:
            summary.update(completed=False, error=f"the metrics could not be computed: {err}")
        if sink is not None:
            summary["units"] = column_units(prepared)
        if flags.raised is not None:
            summary["verdict"] = {"fell": True, "signal": flags.raised[0], "at_s": flags.raised[1]}
        if pacer is not None and engine == "fmpy":
            summary["real_time"] = real_time_report(pacer, result)
        if sink is None:
            write_frame(out, result.frame, summary)
        else:
            commit(out, out / PARTIAL, summary)
    except OSError:
        if sink is not None:
            sink.abandon()
        raise
    return WrittenRun(out, summary, rows, result)
