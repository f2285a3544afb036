"""The controller's laws, one module each, behind one registry (registry.py) and one base (base.py).

Names are exported lazily: the parameter table reads the registry while the laws import the parameter
table, so importing this package must not import the laws themselves.
"""
from __future__ import annotations

from collections.abc import Mapping

from .registry import LAWS, law_class, law_number

__all__ = ["LAWS", "law_number", "load_all", "make_controller", "Controller", "ControllerError", "ParameterError",
           "ControlOutput",
           "ArbfnnController", "DrosmcController", "PidController", "StaController", "QuasiContinuousController",
           "EsoStaController"]
_BASE = ("Controller", "ControllerError", "ParameterError", "ControlOutput", "Command")


def load_all() -> None:
    """Import every law now. Inside an FMU, modules are found in its extracted folder, which a host may
    remove while the modules stay cached: a law imported later would not be found. The slave calls this."""
    for law in LAWS:
        law_class(law.number)


def make_controller(n: int, values: Mapping[str, float] | None = None):
    """The controller that the parameter `law` chooses, with every other parameter at its default."""
    from ..parameters import default_values
    from .base import ControllerError

    law = (values or {}).get("law", default_values(n)["law"])
    try:
        number = law_number(int(law) if isinstance(law, float) and law == int(law) else law)
    except ValueError as err:
        raise ControllerError("law", law, str(err)) from None
    return law_class(number)(n, {**(values or {}), "law": number})


def __getattr__(name: str):
    if name in _BASE:
        from . import base

        return getattr(base, name)
    for law in LAWS:
        if law.cls == name:
            return law_class(law.number)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
