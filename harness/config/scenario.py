"""Scenario files (TOML): the system (FMUs, parameters, connections) apart from the run and its events.

Every key is checked: an unknown key, a missing one or a value of the wrong type is refused with a
ScenarioError naming the file and the key's full dotted path. Nothing in a scenario is evaluated.
The format is documented key by key in docs/guide.md ("Scenario format").
"""
from __future__ import annotations

import csv
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from hosmc.config.catalog import BUILTIN_FMUS, CONTROLLER
from hosmc.errors import ScenarioError
from hosmc.fmu_common.signals import Constant, Pulse, Ramp, Sine, Step, Table
from hosmc.master.algorithms import ALGORITHMS
from hosmc.master.execution import whole_steps

BUILTIN_DIR = Path(__file__).resolve().parent / "scenarios"
IMPLEMENTATIONS = ("python", "native")  # of the built-in controller FMU
CSV_LIMIT_BYTES = 256 << 20  # a csv signal is read whole: larger files are refused, not read until memory ends
# what may name an Enumeration item in a scenario (checked against the FMU's items when it runs)
ITEM_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]{0,63}")


@dataclass(frozen=True)
class FmuSpec:
    name: str
    fmu: str  # a built-in name, or a path to a .fmu (absolute once loaded)
    n: int | None = None  # system order for the built-in controller
    parameters: Mapping[str, Any] = field(default_factory=dict)
    fmi: int | None = None  # FMI version: of the built-in's build (None: 2), or what a file must be (None: any)
    implementation: str = "python"  # of a built-in FMU: "python" (pythonfmu) or "native" (C)

    def __post_init__(self):  # immutable: a change is a new spec (dataclasses.replace, with_parameter)
        object.__setattr__(self, "parameters", MappingProxyType(dict(self.parameters)))

    def __reduce__(self):  # a read-only mapping does not pickle: send a plain copy
        return (FmuSpec, (self.name, self.fmu, self.n, dict(self.parameters), self.fmi, self.implementation))


@dataclass(frozen=True)
class RunSpec:
    horizon_s: float = 10.0
    step_size_s: float = 0.001
    algorithm: str = "gauss-seidel"
    order: tuple = ()
    decimation: Mapping[str, int] = field(default_factory=dict)
    start_time_s: float = 0.0
    record: tuple | None = None  # outputs to record (None: every output of every instance)

    def __post_init__(self):
        object.__setattr__(self, "decimation", MappingProxyType(dict(self.decimation)))
        object.__setattr__(self, "order", tuple(self.order))

    def __reduce__(self):
        return (RunSpec, (self.horizon_s, self.step_size_s, self.algorithm, self.order, dict(self.decimation),
                          self.start_time_s, self.record))


@dataclass(frozen=True)
class Disturbance:
    target: str
    signal: Any


@dataclass(frozen=True)
class Noise:
    target: str
    std: float
    seed: int


@dataclass(frozen=True)
class ParameterChangeSpec:
    target: str
    time_s: float
    value: float


@dataclass(frozen=True)
class Reference:
    target: str  # the instance whose yd[1..] inputs it drives
    signal: Any


@dataclass(frozen=True)
class MetricsSpec:
    output: str  # "" when neither [metrics] nor a controller's x[1] connection names it: refused at the run
    control: str
    settle_band: float = 0.02
    step: tuple | None = None  # (time_s, initial, amplitude) when the reference is a step: step metrics too


@dataclass(frozen=True)
class Scenario:
    path: str
    name: str
    description: str
    table: int | None
    label: str
    fmus: tuple
    connections: tuple  # (source, target) pairs
    run: RunSpec
    reference: Reference | None
    disturbances: tuple
    noise: tuple
    parameter_changes: tuple
    metrics: MetricsSpec
    # wiring the author meant: inputs of a controller left unconnected on purpose, and connections between
    # declared units that differ on purpose (`units_differ = true`): the wiring checks let them pass
    unconnected: tuple = ()
    units_differ: frozenset = frozenset()
    # keys whose value came from elsewhere than the file (an option, an API argument): key -> (where, what), so
    # that a refusal names the place the mistake was made
    origins: Mapping[str, tuple[str, str]] = field(default_factory=dict)

    def refusal(self, err: ScenarioError) -> ScenarioError:
        """The error as the user made it: blamed on the option or argument that set the key, if one did."""
        if err.key in self.origins:
            where, what = self.origins[err.key]
            return ScenarioError(where, what, err.message)
        return err

    def fmu(self, name: str) -> FmuSpec:
        return next(f for f in self.fmus if f.name == name)


class _Section:
    """A TOML table being read: every key taken is checked, the rest is refused at `done`."""

    def __init__(self, file: str, path: str, data: Any):
        self.file, self.path = file, path
        if not isinstance(data, dict):
            raise ScenarioError(file, path or "(top level)", f"must be a table, got {type(data).__name__}")
        self.data = dict(data)

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def take(self, name: str, kind, default: Any = ..., check=None) -> Any:
        if name not in self.data:
            if default is ...:
                raise ScenarioError(self.file, self.key(name), "is required")
            return default
        value = self.data.pop(name)
        value = _coerce(self.file, self.key(name), value, kind)
        if check is not None:
            problem = check(value)
            if problem:
                raise ScenarioError(self.file, self.key(name), problem)
        return value

    def section(self, name: str, default: Any = ...) -> _Section | None:
        if name not in self.data:
            if default is ...:
                raise ScenarioError(self.file, self.key(name), "is required")
            return default
        return _Section(self.file, self.key(name), self.data.pop(name))

    def done(self) -> None:
        if self.data:
            name = sorted(self.data)[0]
            raise ScenarioError(self.file, self.key(name), "unknown key")


def _coerce(file: str, key: str, value: Any, kind) -> Any:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(file, key, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(file, key, f"must be finite, got {value!r}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(file, key, f"must be an integer, got {value!r}")
        return value
    if kind not in _PLAIN:  # pragma: no cover
        raise TypeError(kind)
    if not isinstance(value, kind):
        raise ScenarioError(file, key, f"must be {_PLAIN[kind]}, got {value!r}")
    return value


_PLAIN = {str: "a string", bool: "true or false", list: "a list", dict: "a table"}  # the kinds taken as they are


def _positive(v: float) -> str | None:
    return None if v > 0 else "must be positive"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "must not be negative"


def _qualified(v: str) -> str | None:
    instance, _, variable = v.partition(".")
    return None if instance and variable else "must be of the form instance.variable"


def _signal(sec: _Section, base: Path) -> Any:
    """The signal a section describes (its `kind` and that kind's keys)."""
    kind = sec.take("kind", str, check=lambda k: None if k in _SIGNAL_KINDS else
                    f"unknown signal kind {k!r} (one of {', '.join(_SIGNAL_KINDS)})")
    if kind == "constant":
        return Constant(sec.take("value", float))
    if kind == "step":
        return Step(sec.take("time_s", float), sec.take("amplitude", float), sec.take("initial", float, 0.0))
    if kind == "pulse":
        return Pulse(sec.take("time_s", float), sec.take("duration_s", float, check=_non_negative),
                     sec.take("amplitude", float))
    if kind == "ramp":
        return Ramp(sec.take("time_s", float), sec.take("slope_per_s", float), sec.take("end_time_s", float, math.inf))
    if kind == "sine":
        return Sine(sec.take("amplitude", float), sec.take("frequency_rad_s", float),
                    sec.take("phase_rad", float, 0.0), sec.take("offset", float, 0.0))
    if kind == "table":
        times = [_coerce(sec.file, sec.key("times_s"), v, float) for v in sec.take("times_s", list)]
        values = [_coerce(sec.file, sec.key("values"), v, float) for v in sec.take("values", list)]
        try:
            return Table(times, values)
        except ValueError as err:
            raise ScenarioError(sec.file, sec.key("times_s"), str(err)) from None
    # csv: a time series in a file next to the scenario, linearly interpolated
    name = sec.take("file", str)
    column = sec.take("column", str)
    time_column = sec.take("time_column", str, "time")
    path = (base / name)
    if path.exists() and not path.is_file():  # /dev/zero, a fifo, a folder: nothing that ends
        raise ScenarioError(sec.file, sec.key("file"), f"{path} is not a regular file")
    if path.is_file() and path.stat().st_size > CSV_LIMIT_BYTES:
        raise ScenarioError(sec.file, sec.key("file"), f"{path} holds {path.stat().st_size} bytes, more than the "
                            f"{CSV_LIMIT_BYTES >> 20} MiB a signal's table may")
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        times = [float(r[time_column]) for r in rows]
        values = [float(r[column]) for r in rows]
        return Table(times, values)
    except (OSError, KeyError, ValueError) as err:
        raise ScenarioError(sec.file, sec.key("file"), f"cannot read {column!r} over {time_column!r} from "
                                                       f"{path}: {err}") from None
    except TypeError:  # csv.DictReader gives None for the fields missing from a short row
        short = next(i for i, r in enumerate(rows, start=2) if r.get(time_column) is None or r.get(column) is None)
        raise ScenarioError(sec.file, sec.key("file"), f"{path}: row {short} has too few fields") from None


_SIGNAL_KINDS = ("constant", "step", "pulse", "ramp", "sine", "table", "csv")


def read_toml(path: Path) -> dict:
    """A TOML file as data; an unreadable file or a syntax error is a ScenarioError naming the file."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise ScenarioError(str(path), "(file)", f"cannot be read: {err}") from None
    except UnicodeDecodeError as err:
        raise ScenarioError(str(path), "(file)", f"is not UTF-8 text (byte {err.start}): TOML files are "
                                                 "UTF-8") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(str(path), "(syntax)", str(err)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file (a path, or the name of a built-in scenario such as T1_arbfnn)."""
    path = resolve_scenario_path(path)
    return parse_scenario(read_toml(path), str(path), path.parent)


def resolve_scenario_path(path: str | Path) -> Path:
    """A scenario file, or the built-in scenario of that name. A name that is neither is a ScenarioError with
    the nearest built-in names."""
    p = Path(path)
    if p.exists() or p.suffix == ".toml" and p.parent != Path("."):
        return p
    if p.suffix != ".toml" and (BUILTIN_DIR / f"{p.name}.toml").exists():
        return BUILTIN_DIR / f"{p.name}.toml"
    builtin = [f.stem for f in builtin_scenarios()]
    raise ScenarioError(str(path), "(file)", "no such file, and no built-in scenario of that name"
                        + did_you_mean(p.stem, builtin) + " (`hosmc list` shows the built-in ones)")


def did_you_mean(name: str, choices, what: str = "") -> str:
    """ " (did you mean 'k_2'?)" for the nearest of `choices`, or "" when none is near."""
    import difflib

    near = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.6)
    if not near:
        return ""
    return f" (did you mean {' or '.join(repr(n) for n in near)}{what}?)"


def is_controller(fmu: str) -> bool:
    """Whether an FMU spec names the hosmc controller (built in, or a build of it on disk)."""
    return fmu == CONTROLLER or Path(fmu).name == f"{CONTROLLER}.fmu"


def with_parameter(spec: FmuSpec, name: str, value: Any) -> FmuSpec:
    """The FMU spec with one parameter value replaced. A name for an Enumeration (law = "PID") stays a name
    until the run reads the FMU's items (config/checks.py: with_item_values)."""
    return replace(spec, parameters={**spec.parameters, name: value})


def builtin_scenarios() -> list[Path]:
    return sorted(BUILTIN_DIR.glob("*.toml"))


def default_metrics(connections: list[tuple[str, str]]) -> MetricsSpec:
    """With no [metrics] section: the output is what feeds a controller's x[1], the control that
    controller's u. No plant's column is assumed: without such a connection both are "", which the run
    refuses naming the [metrics] keys to give."""
    for source, target in connections:
        inst, _, var = target.partition(".")
        if var == "x[1]":
            return MetricsSpec(output=source, control=f"{inst}.u")
    return MetricsSpec(output="", control="")


def parse_scenario(data: dict, file: str, base: Path) -> Scenario:
    """A scenario from its TOML data: one reader per section, each refusing what it does not know by key."""
    top = _Section(file, "", data)
    name = top.take("name", str, Path(file).stem)
    description = top.take("description", str, "")
    table = top.take("table", int, None)
    label = top.take("label", str, name)
    system = top.section("system")
    fmus = _read_fmus(system.section("fmus"), file, base)
    names = {f.name for f in fmus}

    def known_instance(qualified: str) -> str | None:
        problem = _qualified(qualified)
        if problem:
            return problem
        inst = qualified.partition(".")[0]
        return None if inst in names else f"no instance {inst!r} in system.fmus (have {', '.join(sorted(names))})"

    connections, units_differ = _read_connections(system, file, known_instance)
    unconnected = tuple(system.take("unconnected", list, []))
    for i, qualified in enumerate(unconnected):
        problem = known_instance(qualified) if isinstance(qualified, str) else "must be a string instance.input"
        if problem:
            raise ScenarioError(file, f"system.unconnected[{i}]", problem)
    system.done()
    run = _read_run(top.section("run", None), file, names, known_instance)
    reference, disturbances, noise, changes = _read_events(top.section("events", None), file, base, names,
                                                           known_instance)
    metrics = _read_metrics(top.section("metrics", None), connections, known_instance)
    if reference is not None and isinstance(reference.signal, Step):  # a step response: python-control's terms
        metrics = replace(metrics, step=(reference.signal.time_s, reference.signal.initial,
                                         reference.signal.amplitude))
    top.done()
    return Scenario(file, name, description, table, label, tuple(fmus), tuple(connections), run, reference,
                    tuple(disturbances), tuple(noise), tuple(changes), metrics, unconnected, frozenset(units_differ))


def _read_fmus(fmus_sec: _Section, file: str, base: Path) -> list[FmuSpec]:
    """[system.fmus.NAME]: the instances, their FMU (built-in or a path), order n, FMI version and parameter
    values."""
    fmus = []
    for inst in list(fmus_sec.data):
        sec = fmus_sec.section(inst)
        if not inst.isidentifier() or not inst.isascii():
            raise ScenarioError(file, sec.path, "an instance name must be an identifier (ASCII letters, digits and "
                                                "_, not starting with a digit): it names files and columns")
        fmu = sec.take("fmu", str)
        if fmu not in BUILTIN_FMUS:
            if not fmu.endswith(".fmu"):
                raise ScenarioError(file, sec.key("fmu"), f"must be a built-in FMU ({', '.join(BUILTIN_FMUS)}) "
                                                          f"or a path ending in .fmu, got {fmu!r}")
            try:
                fmu = str((base / fmu).resolve())
            except (OSError, RuntimeError) as err:  # a symlink loop, say
                raise ScenarioError(file, sec.key("fmu"), f"cannot be resolved: {err}") from None
        n = sec.take("n", int, None, check=lambda v: None if v >= 1 else "must be at least 1")
        if n is not None and fmu != CONTROLLER:
            raise ScenarioError(file, sec.key("n"), f"only the built-in {CONTROLLER} controller takes n")
        fmi = sec.take("fmi", int, None, check=lambda v: None if v in (2, 3) else "must be 2 or 3 (the FMI version)")
        implementation = sec.take("implementation", str, "python", check=lambda v: None if v in IMPLEMENTATIONS
                                  else f"must be one of {', '.join(map(repr, IMPLEMENTATIONS))}")
        if implementation == "native" and fmu not in BUILTIN_FMUS:
            raise ScenarioError(file, sec.key("implementation"), "a native build exists for the built-in FMUs ("
                                f"{', '.join(BUILTIN_FMUS)}); an FMU file is taken as it is")
        params = sec.take("parameters", dict, {})
        for pname, pvalue in params.items():
            if isinstance(pvalue, (dict, list)) or (isinstance(pvalue, str) and not ITEM_NAME.fullmatch(pvalue)):
                raise ScenarioError(file, f"{sec.key('parameters')}.{pname}", f"must be a number, a boolean or the "
                                    f"name of an Enumeration item (law = \"PID\"), got {pvalue!r}")
            if isinstance(pvalue, float) and not math.isfinite(pvalue):
                raise ScenarioError(file, f"{sec.key('parameters')}.{pname}", f"must be finite, got {pvalue!r}")
        sec.done()
        fmus.append(FmuSpec(inst, fmu, n, dict(params), fmi, implementation))
    fmus_sec.done()
    if not fmus:
        raise ScenarioError(file, "system.fmus", "names no FMU")
    return fmus


def _read_connections(system: _Section, file: str, known_instance) -> tuple[list[tuple[str, str]], set]:
    """[[system.connections]]: from = "instance.output", to = "instance.input", and `units_differ = true` where
    the two declared units differ on purpose. The connections, and those that may differ in unit."""
    connections, units_differ = [], set()
    for i, raw in enumerate(system.take("connections", list, [])):
        sec = _Section(file, f"system.connections[{i}]", raw)
        connections.append((sec.take("from", str, check=known_instance), sec.take("to", str, check=known_instance)))
        if sec.take("units_differ", bool, False):
            units_differ.add(connections[-1])
        sec.done()
    return connections, units_differ


def _read_run(run_sec: _Section | None, file: str, names: set[str], known_instance) -> RunSpec:
    """[run]: horizon, step, algorithm, order, decimation, start, recorded columns (defaults: RunSpec's)."""
    if run_sec is None:
        return RunSpec()
    order = tuple(run_sec.take("order", list, []))
    for i, inst in enumerate(order):
        if not isinstance(inst, str):
            raise ScenarioError(file, f"run.order[{i}]", f"must be an instance name, got {inst!r}")
        if inst not in names:
            raise ScenarioError(file, "run.order", f"no instance {inst!r} in system.fmus")
    decimation = run_sec.take("decimation", dict, {})
    for inst, d in decimation.items():
        if inst not in names:
            raise ScenarioError(file, f"run.decimation.{inst}", "no such instance in system.fmus")
        _coerce(file, f"run.decimation.{inst}", d, int)
        if d < 1:
            raise ScenarioError(file, f"run.decimation.{inst}", "must be at least 1")
    record = run_sec.take("record", list, None)
    if record is not None:
        for i, item in enumerate(record):
            problem = known_instance(item) if isinstance(item, str) else f"must be a string, got {item!r}"
            if problem:
                raise ScenarioError(file, f"run.record[{i}]", problem)
        record = tuple(record)
    run = RunSpec(run_sec.take("horizon_s", float, RunSpec.horizon_s, check=_positive),
                  run_sec.take("step_size_s", float, RunSpec.step_size_s, check=_positive),
                  run_sec.take("algorithm", str, RunSpec.algorithm, check=lambda a: None if a in ALGORITHMS else
                               f"must be one of {', '.join(ALGORITHMS)}"),
                  order, dict(decimation), run_sec.take("start_time_s", float, RunSpec.start_time_s), record)
    run_sec.done()
    if run.order and sorted(run.order) != sorted(names):
        raise ScenarioError(file, "run.order", "must name every instance exactly once")
    if whole_steps(run.horizon_s, run.step_size_s) is None:
        raise ScenarioError(file, "run.horizon_s", f"{run.horizon_s} s is not a whole number of steps of "
                                                   f"{run.step_size_s} s")
    t0, h = run.start_time_s, run.step_size_s
    if abs((t0 + h) - t0 - h) > 1e-6 * h or abs((t0 + run.horizon_s) - t0 - run.horizon_s) > 1e-6 * h:
        raise ScenarioError(file, "run.start_time_s", f"at {t0!r} s a step of {h!r} s is below the resolution "
                                                      "of the clock (double precision): choose a smaller start")
    for inst, d in run.decimation.items():
        if d * h > run.horizon_s:
            raise ScenarioError(file, f"run.decimation.{inst}", f"{d} steps of {h!r} s is longer than the "
                                                                f"horizon of {run.horizon_s!r} s")
    return run


def _read_events(events: _Section | None, file: str, base: Path, names: set[str], known_instance) -> tuple:
    """[events]: the reference, disturbances, sensor noise and parameter changes."""
    reference, disturbances, noise, changes = None, [], [], []
    if events is None:
        return reference, disturbances, noise, changes
    ref_sec = events.section("reference", None)
    if ref_sec is not None:
        target = ref_sec.take("target", str, check=lambda v: None if v in names else
                              f"no instance {v!r} in system.fmus")
        reference = Reference(target, _signal(ref_sec, base))
        ref_sec.done()
    for i, raw in enumerate(events.take("disturbances", list, [])):
        sec = _Section(file, f"events.disturbances[{i}]", raw)
        target = sec.take("target", str, check=known_instance)
        disturbances.append(Disturbance(target, _signal(sec, base)))
        sec.done()
    for i, raw in enumerate(events.take("noise", list, [])):
        sec = _Section(file, f"events.noise[{i}]", raw)
        noise.append(Noise(sec.take("target", str, check=known_instance),
                           sec.take("std", float, check=_non_negative),
                           sec.take("seed", int, check=lambda v: None if v >= 0 else "must not be negative")))
        sec.done()
    for i, raw in enumerate(events.take("parameter_changes", list, [])):
        sec = _Section(file, f"events.parameter_changes[{i}]", raw)
        changes.append(ParameterChangeSpec(sec.take("target", str, check=known_instance),
                                           sec.take("time_s", float), sec.take("value", float)))
        sec.done()
    events.done()
    return reference, disturbances, noise, changes


def _read_metrics(metrics_sec: _Section | None, connections: list, known_instance) -> MetricsSpec:
    """[metrics]: the columns the metrics use; without it, what the connections say (default_metrics)."""
    metrics = default_metrics(connections)
    if metrics_sec is None:
        return metrics
    metrics = MetricsSpec(metrics_sec.take("output", str, metrics.output, check=known_instance),
                          metrics_sec.take("control", str, metrics.control, check=known_instance),
                          metrics_sec.take("settle_band", float, metrics.settle_band, check=_positive))
    metrics_sec.done()
    return metrics
