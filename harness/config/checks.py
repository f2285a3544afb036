"""Every problem of a scenario against its FMUs' model descriptions, before any FMU code runs: references
to variables, parameter names and types, recorded columns, event targets, the wiring a controller needs and
the units of connections; and the values of Enumeration items given by name."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from hosmc.config.catalog import BUILTIN_FMUS, CONTROLLER
from hosmc.config.scenario import Scenario, did_you_mean, is_controller
from hosmc.errors import ScenarioError
from hosmc.studies.metrics import REFERENCE_COLUMN


def _type_problem(declared: str, value) -> str | None:
    """Why a scenario value does not fit an FMU variable's type exactly (no bool for a number, no 2.9 for an
    Integer), or None."""
    if declared == "Boolean":
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"must be a number, got {value!r}"
    if declared in ("Integer", "Enumeration") and not isinstance(value, int):
        return f"must be an integer, got {value!r}"
    if declared in ("Integer", "Enumeration") and not -2 ** 31 <= value < 2 ** 31:
        return f"{value!r} does not fit a 32-bit integer (FMI 2.0's Integer; it would wrap around)"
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
