"""From a Scenario to a finished run: resolve (and if needed build) the FMUs, wire an Execution, run it."""
from __future__ import annotations

import atexit
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from hosmc.builder.package import CONTROLLER, build_controller, build_plant, is_current
from hosmc.builder.unpack import safe_extract
from hosmc.config.catalog import BUILTIN_FMUS
from hosmc.config.scenario import Scenario
from hosmc.errors import ScenarioError
from hosmc.master.algorithms import ALGORITHMS
from hosmc.master.execution import Connection, Execution, RunResult
from hosmc.master.manipulators import InputSignal, ParameterChange, ReferenceGenerator, SensorNoise
from hosmc.master.observers import ProgressDisplay, Recorder
from hosmc.master.slave import major_version, open_slave
from hosmc.progress import say

REFERENCE_COLUMN = "reference.y_d"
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


def build_execution(scenario: Scenario, paths: dict[str, Path], progress: bool = False,
                    slave_cache: dict | None = None, sink=None, calls_kind=None):
    """The Execution, the per-instance parameters and the Recorder that a scenario describes.
    With `slave_cache`, instances are taken from it (and put in it) to be reused across runs; with `sink`
    (results.CsvStream) the rows are streamed to it."""
    def load(spec):
        try:
            return open_slave(spec.name, paths[spec.name], extracted(paths[spec.name]), calls_kind)
        except ScenarioError:
            raise
        except Exception as err:  # a broken archive or model description: named, not a traceback
            raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.fmu",
                                f"{paths[spec.name]} cannot be loaded: {type(err).__name__}: {err}") from None

    def slave(spec):
        if slave_cache is None:
            return load(spec)
        key = (spec.name, str(paths[spec.name]))
        if key not in slave_cache:
            slave_cache[key] = load(spec)
        return slave_cache[key]

    slaves = [slave(spec) for spec in scenario.fmus]
    run = scenario.run
    algorithm = ALGORITHMS[run.algorithm](run.order)
    execution = Execution(slaves, [Connection(s, t) for s, t in scenario.connections], algorithm,
                          run.step_size_s, run.start_time_s, run.decimation, name=scenario.name,
                          record=None if run.record is None else set(run.record) | {scenario.metrics.output,
                                                                                    scenario.metrics.control})
    by_name = {s.name: s for s in slaves}
    for i, (source, target) in enumerate(scenario.connections):
        for key, qualified in (("from", source), ("to", target)):
            inst, _, var = qualified.partition(".")
            if var not in by_name[inst].variables:
                raise ScenarioError(scenario.path, f"system.connections[{i}].{key}",
                                    f"{inst} ({paths[inst].name}) has no variable {var!r}")
    for spec in scenario.fmus:
        for pname, value in spec.parameters.items():
            var, key = by_name[spec.name].variables.get(pname), f"system.fmus.{spec.name}.parameters.{pname}"
            if var is None or var.causality != "parameter":
                raise ScenarioError(scenario.path, key, f"{paths[spec.name].name} has no parameter {pname!r}")
            problem = _type_problem(var.type, value)
            if problem:
                raise ScenarioError(scenario.path, key, f"{problem} ({paths[spec.name].name} declares {pname} "
                                                        f"{var.type})")
    run = scenario.run
    columns = [(f"run.record[{i}]", name) for i, name in enumerate(run.record or ())] + \
        [("metrics.output", scenario.metrics.output), ("metrics.control", scenario.metrics.control)]
    for key, qualified in columns:  # recorded columns are outputs, and inputs the master sets
        inst, _, var = qualified.partition(".")
        if inst == "reference" and var == "y_d" and key.startswith("metrics"):
            continue
        found = by_name[inst].variables.get(var) if inst in by_name else None
        if found is None or found.causality not in ("output", "input"):
            raise ScenarioError(scenario.path, key, f"{qualified!r} is not a column a run records: "
                                f"{paths[inst].name if inst in by_name else inst} has no output or input {var!r}")
    targets = [(f"events.disturbances[{i}].target", d.target) for i, d in enumerate(scenario.disturbances)] + \
        [(f"events.noise[{i}].target", n.target) for i, n in enumerate(scenario.noise)]
    for key, qualified in targets:
        inst, _, var = qualified.partition(".")
        found = by_name[inst].variables.get(var)
        if found is None or found.causality != "input" or found.type != "Real":
            raise ScenarioError(scenario.path, key, f"{paths[inst].name} has no Real input {var!r}")
    signals = {}
    if scenario.reference is not None:
        target = by_name[scenario.reference.target]
        count = 0
        while f"yd[{count + 1}]" in target.variables:
            count += 1
        if count == 0:
            raise ScenarioError(scenario.path, "events.reference.target", f"{target.name} has no yd[1] input")
        reference = ReferenceGenerator(target.name, scenario.reference.signal, count)
        execution.add_manipulator(reference)
        signals[REFERENCE_COLUMN] = reference.value
    else:
        signals[REFERENCE_COLUMN] = lambda t: 0.0
    for d in scenario.disturbances:
        execution.add_manipulator(InputSignal(d.target, d.signal))
    for nz in scenario.noise:
        execution.add_manipulator(SensorNoise(nz.target, nz.std, nz.seed))
    for i, c in enumerate(scenario.parameter_changes):
        inst, _, pname = c.target.partition(".")
        var, key = by_name[inst].variables.get(pname), f"events.parameter_changes[{i}].target"
        if var is None or var.causality not in ("parameter", "input"):
            raise ScenarioError(scenario.path, key, f"{paths[inst].name} has no parameter {pname!r}")
        if var.causality == "parameter" and var.variability != "tunable":
            raise ScenarioError(scenario.path, key, f"{pname} of {inst} ({paths[inst].name}) is a {var.variability} "
                                "parameter: FMI 2.0 lets only tunable parameters change during a run")
        execution.add_manipulator(ParameterChange(c.target, c.time_s, c.value))
    recorder = Recorder(signals, sink=sink)
    execution.add_recorder(recorder)
    if progress:
        execution.add_observer(ProgressDisplay(run.horizon_s))
    parameters = {spec.name: dict(spec.parameters) for spec in scenario.fmus}
    return execution, parameters, recorder


@dataclass
class PreparedRun:
    """A run checked and wired, before its first FMU call."""

    scenario: Scenario
    execution: Execution
    parameters: dict
    recorder: Recorder
    keep_instances: bool

    def stream_to(self, sink) -> None:
        """Stream the rows to `sink` (results.CsvStream) instead of keeping them."""
        self.recorder.sink = sink


def prepare_run(scenario: Scenario, fmu_dir: Path, progress: bool = False, timing: bool = False,
                pacer=None, slave_cache: dict | None = None, sink=None, calls_kind=None) -> PreparedRun:
    """Everything up to the first FMU call: the FMUs located (and built), their model descriptions read and
    every reference of the scenario checked against them (ScenarioError naming the key). No FMU code has run.
    `calls_kind`: the per-step binding class of every Slave (default: the compiled one)."""
    execution, parameters, recorder = build_execution(scenario, fmu_paths(scenario, fmu_dir), progress, slave_cache,
                                                      sink, calls_kind)
    execution.timing = timing or pacer is not None
    if pacer is not None:
        execution.add_observer(pacer)
    try:
        execution.wire()
    except KeyError as err:
        raise ScenarioError(scenario.path, "system.connections / events", str(err.args[0])) from None
    return PreparedRun(scenario, execution, parameters, recorder, slave_cache is not None)


def run_prepared(prepared: PreparedRun) -> RunResult:
    """Run what `prepare_run` made; a failure midway is in the result, with the rows recorded so far."""
    run = prepared.scenario.run
    result = prepared.execution.run(run.start_time_s + run.horizon_s, prepared.parameters,
                                    keep_instances=prepared.keep_instances)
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
