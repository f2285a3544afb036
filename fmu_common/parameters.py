"""The parameter-spec type of both FMUs and its per-value validation.

A slave declares its parameters once as ParamSpec rows; the slave registers them, the build copies units and
ranges into modelDescription.xml, and `check_values` refuses invalid values by name before the model uses
them (each FMU adds the checks that relate several parameters).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    """One FMU parameter: what the slave registers and what the model description says of it."""

    name: str
    default: float
    description: str
    kind: str = "real"  # "real" or "integer"
    unit: str | None = None
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False  # the value must be strictly above min
    tunable: bool = True  # structural parameters are fixed: FMI 2.0 refuses them after initialization
    items: tuple = ()  # an integer with named values: ((name, value, description), ...): an FMI Enumeration
    type_name: str | None = None  # the Enumeration's type in the model description


@dataclass(frozen=True)
class ParameterProblem:
    """Why one parameter value is refused."""

    name: str
    value: object
    reason: str

    def __str__(self) -> str:
        return f"parameter {self.name} = {self.value!r} is invalid: {self.reason}"


def check_values(specs: Iterable[ParamSpec], values: Mapping[str, float]) -> list[ParameterProblem]:
    """Every problem of type, finiteness and range (empty when each value is usable on its own)."""
    problems: list[ParameterProblem] = []
    by_name = {s.name: s for s in specs}
    for name in values:
        if name not in by_name:
            problems.append(ParameterProblem(name, values[name], "unknown parameter"))
    for name, spec in by_name.items():
        v = values.get(name, spec.default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            problems.append(ParameterProblem(name, v, "not a number"))
            continue
        if not math.isfinite(v):
            problems.append(ParameterProblem(name, v, "not finite"))
            continue
        if spec.kind == "integer" and v != int(v):
            problems.append(ParameterProblem(name, v, "not an integer"))
            continue
        if spec.min is not None and (v < spec.min or (spec.min_exclusive and v == spec.min)):
            relation = ">" if spec.min_exclusive else ">="
            problems.append(ParameterProblem(name, v, f"must be {relation} {spec.min:g}"))
        if spec.max is not None and v > spec.max:
            problems.append(ParameterProblem(name, v, f"must be <= {spec.max:g}"))
    return problems


def power_problems(get, powers: Iterable[tuple[str, int]]) -> list[ParameterProblem]:
    """The parameters whose powers a law computes and that overflow a double: refused by name, not met as
    an arithmetic error at initialization."""
    problems = []
    for name, power in powers:
        try:
            ok = math.isfinite(float(get(name)) ** power)
        except OverflowError:
            ok = False
        if not ok:
            problems.append(ParameterProblem(name, get(name), f"too large: the law computes its power {power}, "
                                             "which overflows a double"))
    return problems
