"""The one registry of the controller's laws: number, name, module, class. The `law` parameter's range and
description, `hosmc list`, and the names scenarios may use (`law = "PID"`) are all generated from it.

Adding a law is one module in this folder (a Controller subclass, see base.py) and one row here. The table
holds no classes, so the parameter table can read it without importing the laws (which import it back).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Law:
    number: int  # the value of the FMU parameter `law` (fixed forever: scenarios store it)
    name: str  # what scenarios, sweeps and --set may say instead of the number
    module: str  # fmu_src/laws/<module>.py
    cls: str
    summary: str


LAWS = (
    Law(1, "ARBFNN-CROSMC", "arbfnn", "ArbfnnController", "the paper's law (eqs. 21-24, 31)"),
    Law(2, "DROSMC", "drosmc", "DrosmcController", "the paper's discontinuous baseline (eq. 18)"),
    Law(3, "PID", "pid", "PidController", "the paper's PID baseline"),
    Law(4, "STA", "sta", "StaController", "super-twisting"),
    Law(5, "QC-HOSM", "qc", "QuasiContinuousController", "Levant's quasi-continuous HOSM on e (n <= 3)"),
    Law(6, "ESO-STA", "eso_sta", "EsoStaController", "ESO + super-twisting"),
)
BY_NUMBER = {law.number: law for law in LAWS}
_BY_NAME = {law.name: law.number for law in LAWS}
# the numbers the laws' own modules and the parameter table name (a new row needs no name here)
LAW_ARBFNN, LAW_DROSMC, LAW_PID, LAW_STA, LAW_QC, LAW_ESO_STA = (
    _BY_NAME[name] for name in ("ARBFNN-CROSMC", "DROSMC", "PID", "STA", "QC-HOSM", "ESO-STA"))


def law_number(value: int | str) -> int:
    """The number of a law given by its number or its name (case-insensitive); ValueError naming the choices."""
    if isinstance(value, str):
        for law in LAWS:
            if law.name.lower() == value.strip().lower():
                return law.number
    elif not isinstance(value, bool) and isinstance(value, int) and value in BY_NUMBER:
        return value
    raise ValueError(f"no law {value!r}: one of " + ", ".join(f"{law.number} = {law.name!r}" for law in LAWS))


def description() -> str:
    """The `law` parameter's description in the model description."""
    return "Control law: " + ", ".join(f"{law.number} = {law.name} ({law.summary})" for law in LAWS)


def law_class(number: int):
    """The Controller subclass of a law (imported on first use)."""
    law = BY_NUMBER[number]
    return getattr(importlib.import_module(f"{__package__}.{law.module}"), law.cls)
