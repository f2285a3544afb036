"""hosmc controller: its laws (pure Python/numpy, one module each in laws/) and their pythonfmu slave."""
from .laws import (
                   ArbfnnController,
                   Controller,
                   ControllerError,
                   ControlOutput,
                   DrosmcController,
                   PidController,
                   make_controller,
)
from .parameters import LAW_ARBFNN, LAW_DROSMC, LAW_PID, default_values, parameter_specs, validate

__all__ = ["ArbfnnController", "Controller", "ControllerError", "ControlOutput", "DrosmcController",
           "PidController", "make_controller", "LAW_ARBFNN", "LAW_DROSMC", "LAW_PID", "default_values",
           "parameter_specs", "validate"]
