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
from hosmc.config.checks import reference_width, scenario_problems, with_item_values
from hosmc.config.scenario import Scenario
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


_NATIVE = {"on": False}  # `--native`: every built-in FMU of this process's runs is the native build


def use_native(on: bool = True) -> None:
    """Make every built-in FMU the native (C) build, whatever its scenario says (`--native`)."""
    _NATIVE["on"] = on


def native_builds() -> bool:
    """Whether `--native` made every built-in FMU of this process native (the SSP export's signal sources too)."""
    return _NATIVE["on"]


def builtin_fmu_path(fmu_dir: Path, name: str, n: int | None, enumerations: bool = True,
                     fmi: int | None = None, implementation: str = "python") -> Path:
    """Where a built-in FMU lives in fmu_dir (built there on first use, rebuilt when its sources changed).
    The controller for n = 2 is at the top, other orders in nN/; `enumerations=False` (libcosim, which drops
    FMI 2.0 Enumerations) is the build whose `law` is an Integer, in integer_law/; FMI 3.0 builds are in fmi3/
    (the same layout below it)."""
    fmu_dir = Path(fmu_dir)
    fmi = fmi or 2
    if fmi == 3:
        fmu_dir = fmu_dir / "fmi3"
    if implementation == "native" or _NATIVE["on"]:
        from hosmc.builder.native import build_native, is_current_native

        n, enumerations = n or 2, enumerations or name != CONTROLLER  # only the controller has an Enumeration
        folder = fmu_dir / "native" / ("" if enumerations else "integer_law")
        path = folder / (f"{name}.fmu" if name != CONTROLLER or n == 2 else f"n{n}/{name}.fmu")
        if not is_current_native(path, name, n, fmi, enumerations):
            say(f"building {path} (native, FMI {fmi}.0{f', n = {n}' if name == CONTROLLER else ''}; once, until "
                "its sources change)")
            build_native(name, path, n, fmi=fmi, enumerations=enumerations)
        return path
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
        path = builtin_fmu_path(fmu_dir, spec.fmu, spec.n, enumerations, spec.fmi, spec.implementation) \
            if spec.fmu in BUILTIN_FMUS \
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


def _check_binary(slave, scenario: Scenario, spec) -> None:
    """An FMU that has no binary for this machine is refused by key before anything is instantiated."""
    import fmpy

    folder = fmpy.platform_tuple if slave.fmi == 3 else fmpy.platform
    identifier = slave.model.coSimulation.modelIdentifier
    binary = Path(slave.unzip_dir) / "binaries" / folder / f"{identifier}{fmpy.sharedLibraryExtension}"
    if not binary.is_file():
        shipped = sorted(p.name for p in (Path(slave.unzip_dir) / "binaries").glob("*")) or ["none"]
        raise ScenarioError(scenario.path, f"system.fmus.{spec.name}.fmu", f"{slave.fmu_path.name} has no binary for "
                            f"this machine (binaries/{folder}/{binary.name}; it ships: {', '.join(shipped)})")


def _load_slaves(scenario: Scenario, paths: dict[str, Path], slave_cache: dict | None, calls_kind) -> list:
    """One Slave per instance (its model description read, no FMU code run); with `slave_cache`, reused."""
    def load(spec):
        try:
            slave = open_slave(spec.name, paths[spec.name], extracted(paths[spec.name]), calls_kind)
            _check_binary(slave, scenario, spec)
            return slave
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


def prepare_run(scenario: Scenario, fmu_dir: Path | None, progress: bool = False, timing: bool = False,
                pacer=None, slave_cache: dict | None = None, sink=None, calls_kind=None,
                paths: dict[str, Path] | None = None) -> PreparedRun:
    """Everything up to the first FMU call: the FMUs located (and built), their model descriptions read and
    every reference of the scenario checked against them (ScenarioError naming the key). No FMU code has run.
    `calls_kind`: the per-step binding class of every Slave (default: the compiled one); `paths`: the FMU of
    every instance, given (a study's worker has its shipped copies), instead of located from fmu_dir."""
    execution, recorder = build_execution(scenario, paths or fmu_paths(scenario, fmu_dir), progress, slave_cache,
                                          sink, calls_kind)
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
        prepared.recorder.flush(final=True)  # the rows not yet written, a failed run's included
        result.frame = prepared.recorder.to_pandas()
    return result


def run_scenario(scenario: Scenario, fmu_dir: Path | None, progress: bool = False, timing: bool = False,
                 pacer=None, slave_cache: dict | None = None, sink=None, calls_kind=None,
                 paths: dict[str, Path] | None = None) -> RunResult:
    """Run a scenario in the fmpy master; a failure midway is in the result, with the rows recorded so far.
    `pacer` (a RealTimePacer) paces the steps to the wall clock; `timing` keeps every doStep's duration;
    with `sink` (results.CsvStream) every row goes to it and the result's frame is empty."""
    return run_prepared(prepare_run(scenario, fmu_dir, progress, timing, pacer, slave_cache, sink, calls_kind,
                                    paths))
