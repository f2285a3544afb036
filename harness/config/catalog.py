"""The one registry of built-in FMUs: what `fmu = NAME` in a scenario names, and where its sources live.

A new plant is a folder like plant_fmu/ over fmu_common/ (mapped into the `hosmc` package in pyproject.toml)
and one row here.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BuiltinFmu:
    identifier: str  # the model identifier, the FMU's file name and the scenario's `fmu = NAME`
    package: str  # the importable package of its slave
    module: str  # the slave module in it (the class is named like the identifier)
    role: str  # "controller" or "plant"
    summary: str


CONTROLLER = "ArbfnnHosmc"
BUILTIN_FMUS: dict[str, BuiltinFmu] = {f.identifier: f for f in (
    BuiltinFmu(CONTROLLER, "hosmc.fmu_src", "arbfnn_hosmc_slave", "controller",
               "the ARBFNN-CROSMC controller and its baselines (build argument n: the system order)"),
    BuiltinFmu("CartPole", "hosmc.plant_fmu", "cart_pole_slave", "plant",
               "the paper's inverted pendulum on a cart, with the benchmark's model uncertainty"),
    BuiltinFmu("Duffing", "hosmc.duffing_fmu", "duffing_slave", "plant",
               "a Duffing oscillator with hardening spring and friction (the second plant)"),
)}
PLANTS = tuple(name for name, f in BUILTIN_FMUS.items() if f.role == "plant")
