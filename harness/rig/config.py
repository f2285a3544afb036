"""The rig file: one TOML file for both roles of a hardware-in-the-loop link, the controller (`hosmc rig`) and the
bench (`hosmc rig-plant`).

It names a scenario (the controller's parameters and reference, the bench's plant and disturbances), which of
its instances is the controller and which the bench, the period, the two UDP addresses (each side binds its own
and sends to the other's) and the two frames' layouts. Everything is checked at load, the variables against the
FMUs' model descriptions: a mistake is one line naming the key (ScenarioError), never a loop that starts wrong.
"""
from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass, field
from pathlib import Path

from hosmc.config.scenario import _Section, did_you_mean, load_scenario, read_toml
from hosmc.errors import ScenarioError
from hosmc.rig.frames import MAX_DATAGRAM, ROLES, TYPES, Field, Layout

BUILTIN_RIGS = Path(__file__).resolve().parent.parent / "config" / "rigs"
MIN_PERIOD_S = {"native": 1e-4, "python": 5e-4}  # the shortest period each controller build keeps here, with margin


@dataclass(frozen=True)
class FailSafeSpec:
    stale_after: int = 20  # periods without a fresh measurement before the fail-safe engages
    resume_after: int = 5  # fresh measurements in a row before control resumes
    safe_value: float = 0.0  # what the control fields carry in fail-safe
    ramp_s: float = 0.0  # 0: at once; else a linear ramp from the last output over this time
    on_resume: str = "hold"  # "hold": the law's state as it was when it stopped; "reset": as after initialization


@dataclass(frozen=True)
class Rig:
    path: str
    name: str
    description: str
    scenario_path: str
    controller: str  # the scenario's instance that `hosmc rig` runs
    bench: str  # the one `hosmc rig-plant` serves
    period_s: float
    duration_s: float
    controller_address: tuple[str, int]
    bench_address: tuple[str, int]
    measurement: Layout  # bench -> controller
    control: Layout  # controller -> bench
    failsafe: FailSafeSpec
    wait: str = "sleep"  # "sleep" (the last 0.2 ms spun) or "busy"
    lockstep_timeout_s: float = 5.0  # lockstep: how long a side waits for the other's frame
    start_timeout_s: float = 30.0  # how long a side waits for the other to appear
    scenario: object = field(default=None, compare=False)


def resolve_rig_path(path: str | Path) -> Path:
    p = Path(path)
    if p.exists() or p.suffix == ".toml" and p.parent != Path("."):
        return p
    if (BUILTIN_RIGS / f"{p.name}.toml").exists():
        return BUILTIN_RIGS / f"{p.name}.toml"
    raise ScenarioError(str(path), "(file)", "no such file, and no built-in rig of that name"
                        + did_you_mean(p.stem, [f.stem for f in builtin_rigs()]) + " (`hosmc list` shows them)")


def builtin_rigs() -> list[Path]:
    return sorted(BUILTIN_RIGS.glob("*.toml"))


def _address(text: str) -> str | None:
    host, _, port = text.rpartition(":")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return f"must be HOST:PORT with a numeric IPv4 or IPv6 host (no name lookup on a rig), got {text!r}"
    if not port.isdigit() or not 0 < int(port) < 65536:
        return f"the port must be 1-65535, got {port!r}"
    return None


def _split(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host.strip("[]"), int(port)


def load_rig(path: str | Path) -> Rig:
    """Read and check a rig file's own keys (the variables are checked against the FMUs by `check_variables`)."""
    path = resolve_rig_path(path)
    file = str(path)
    top = _Section(file, "", read_toml(path))
    name = top.take("name", str, path.stem)
    description = top.take("description", str, "")
    scenario_ref = top.take("scenario", str)
    scenario_path = str(path.parent / scenario_ref) if scenario_ref.endswith(".toml") else scenario_ref
    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as err:
        raise ScenarioError(file, "scenario", str(err)) from None
    instances = [f.name for f in scenario.fmus]
    is_instance = lambda v: None if v in instances else f"is not an instance of the scenario (it has {instances})"
    controller = top.take("controller", str, check=is_instance)
    bench = top.take("bench", str, check=is_instance)
    if controller == bench:
        raise ScenarioError(file, "bench", "must be another instance than the controller")
    period = top.take("period_s", float, check=lambda v: None if v > 0 else "must be positive")
    duration = top.take("duration_s", float, scenario.run.horizon_s,
                        check=lambda v: None if v > 0 else "must be positive")
    wait = top.take("wait", str, "sleep", check=lambda v: None if v in ("sleep", "busy") else
                    "must be \"sleep\" or \"busy\"")
    lockstep_timeout = top.take("lockstep_timeout_s", float, 5.0, check=lambda v: None if v > 0 else "must be positive")
    start_timeout = top.take("start_timeout_s", float, 30.0, check=lambda v: None if v > 0 else "must be positive")
    transport = top.section("transport")
    kind = transport.take("kind", str, "udp", check=lambda v: None if v == "udp" else
                          "only \"udp\" so far (a CAN transport is not built yet)")
    del kind
    controller_address = _split(transport.take("controller", str, check=_address))
    bench_address = _split(transport.take("bench", str, check=_address))
    if controller_address == bench_address:
        raise ScenarioError(file, "transport.bench", "must differ from transport.controller")
    transport.done()
    measurement = _layout(top.section("measurement"), file)
    control = _layout(top.section("control"), file)
    for sec, layout in (("measurement", measurement), ("control", control)):
        if layout.sequence is None:
            raise ScenarioError(file, f"{sec}.fields", "needs a field with role = \"sequence\" (uint16 or uint32): "
                                "without it a lost, repeated or late frame cannot be told from a fresh one")
        if not layout.values:
            raise ScenarioError(file, f"{sec}.fields", "carries no value (a field with from and to)")
    fs = top.section("failsafe", None)
    failsafe = FailSafeSpec()
    if fs is not None:
        whole = lambda v: None if v >= 1 else "must be at least 1"
        failsafe = FailSafeSpec(
            fs.take("stale_after", int, 20, check=whole), fs.take("resume_after", int, 5, check=whole),
            fs.take("safe_value", float, 0.0), fs.take("ramp_s", float, 0.0,
                                                       check=lambda v: None if v >= 0 else "must not be negative"),
            fs.take("on_resume", str, "hold", check=lambda v: None if v in ("hold", "reset") else
                    "must be \"hold\" or \"reset\""))
        fs.done()
    top.done()
    for f in control.values:
        if not f.low <= failsafe.safe_value <= f.high:
            raise ScenarioError(file, "failsafe.safe_value", f"{failsafe.safe_value} is outside the range of the "
                                f"control field {f.source} ([{f.low}, {f.high}])")
    return Rig(file, name, description, scenario_path, controller, bench, period, duration, controller_address,
               bench_address, measurement, control, failsafe, wait, lockstep_timeout, start_timeout, scenario)


def _layout(sec: _Section, file: str) -> Layout:
    byte_order = sec.take("byte_order", str, "little", check=lambda v: None if v in ("little", "big") else
                          "must be \"little\" or \"big\"")
    raw_fields = sec.take("fields", list)
    fields, at = [], 0
    for i, raw in enumerate(raw_fields):
        fsec = _Section(file, f"{sec.path}.fields[{i}]", raw)
        role = fsec.take("role", str, "value", check=lambda v: None if v in ROLES else f"must be one of {ROLES}")
        kind = fsec.take("type", str, "float64", check=lambda v: None if v in TYPES else
                         f"unknown type{did_you_mean(v, TYPES)} (one of {', '.join(TYPES)})")
        integer = TYPES[kind][1] is not None
        if role in ("sequence", "echo") and kind not in ("uint16", "uint32"):
            raise ScenarioError(file, fsec.key("type"), f"{kind}: a counter must be uint16 or uint32")
        if role == "timestamp" and integer:
            raise ScenarioError(file, fsec.key("type"), f"{kind}: a timestamp must be float64 or float32 (seconds)")
        offset = fsec.take("at_byte", int, at, check=lambda v: None if v >= 0 else "must not be negative")
        source = target = ""
        scale, bias, low, high = 1.0, 0.0, -math.inf, math.inf
        if role == "value":
            qualified = lambda v: None if "." in v.strip(".") else "must be instance.variable"
            source = fsec.take("from", str, check=qualified)
            target = fsec.take("to", str, check=qualified)
            scale = fsec.take("scale", float, 1.0, check=lambda v: None if v != 0 else "must not be zero")
            bias = fsec.take("offset", float, 0.0)
            low = fsec.take("min", float, -math.inf)
            high = fsec.take("max", float, math.inf, check=lambda v, low=low: None if v >= low else
                             "must be at least min")
            if not integer and (scale != 1.0 or bias != 0.0):
                raise ScenarioError(file, fsec.key("scale"), "scale and offset are for integer fields")
        fsec.done()
        f = Field(role, kind, offset, source, target, scale, bias, low, high)
        fields.append(f)
        at = offset + f.size
        if role != "value" and any(g.role == role for g in fields[:-1]):
            raise ScenarioError(file, fsec.key("role"), f"a second {role} field")
    layout = Layout(fields, byte_order)
    sec.done()
    clash = layout.overlaps()
    if clash:
        raise ScenarioError(file, f"{sec.path}.fields[{clash[1]}].at_byte", f"overlaps fields[{clash[0]}]")
    if layout.size > MAX_DATAGRAM:
        raise ScenarioError(file, f"{sec.path}.fields", f"the frame is {layout.size} bytes, longer than a UDP "
                            f"datagram ({MAX_DATAGRAM} bytes)")
    return layout


def check_variables(rig: Rig, variables: dict[str, dict], implementation: str) -> None:
    """Every value field against the FMUs (`variables`: instance -> name -> fmpy variable) and the scenario's
    wiring; the period against what the controller build keeps."""
    file = rig.path
    for sec, layout, source_instance, target_instance in (("measurement", rig.measurement, rig.bench, rig.controller),
                                                           ("control", rig.control, rig.controller, rig.bench)):
        for i, f in enumerate(layout.fields):
            if f.role != "value":
                continue
            for end, qualified, instance, causality in (("from", f.source, source_instance, "output"),
                                                        ("to", f.target, target_instance, "input")):
                key = f"{sec}.fields[{i}].{end}"
                inst, _, var = qualified.partition(".")
                if inst != instance:
                    raise ScenarioError(file, key, f"{qualified!r}: a {sec} field goes from {source_instance} to "
                                        f"{target_instance}")
                known = variables[inst]
                if var not in known:
                    raise ScenarioError(file, key, f"{inst} has no variable {var!r}" + did_you_mean(var, known))
                v = known[var]
                if v.causality != causality:
                    article = "an" if v.causality[0] in "aeiou" else "a"
                    raise ScenarioError(file, key, f"{qualified} is {article} {v.causality}, not an {causality}")
                if v.type != "Real":
                    raise ScenarioError(file, key, f"{qualified} is {v.type}: frames carry Real variables")
        carried = {(f.source, f.target) for f in layout.values}
        for source, target in rig.scenario.connections:
            if source.startswith(source_instance + ".") and target.startswith(target_instance + ".") and \
                    (source, target) not in carried:
                raise ScenarioError(file, f"{sec}.fields", f"carries no field for {source} -> {target} (a "
                                    "connection of the scenario)")
    floor = MIN_PERIOD_S[implementation]
    if rig.period_s < floor:
        raise ScenarioError(file, "period_s", f"{rig.period_s:g} s is shorter than the {floor:g} s this loop keeps "
                            f"with the {implementation} controller on a general-purpose OS")

