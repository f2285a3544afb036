"""The base of the plant FMUs: held inputs, an explicit integrator over each communication step, a `fallen`
flag, parameter checks by name and a JSON state. A plant says only its variables and its physics.

Convention every plant follows (the harness relies on it): a Boolean output `fallen` is true when the plant
has left its operating range, which makes a run a failed one in sweeps and tuning.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from pythonfmu import Fmi2Causality

from .parameters import ParamSpec, check_values
from .slave import HosmcSlave, fill, flag_slots, packer, real_slots

MAX_SUBSTEPS = 1_000_000  # about 4 s of work: a larger communication step is refused, not ground through


class PlantSlave(HosmcSlave):
    """A plant FMU: subclasses set the tables below and implement `_physics`, `_advance`, `_initial_state`
    and `_is_fallen`."""

    PARAMETERS: Sequence[ParamSpec] = ()
    INPUTS: Sequence[tuple[str, str, str]] = ()  # (name, unit, description)
    OUTPUTS: Sequence[tuple[str, str, int, str]] = ()  # (name, unit, index into the state, description)
    STATE_SIZE = 0
    FALLEN_DESCRIPTION = "True when the plant has left its operating range"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = {s.name: s.default for s in self.PARAMETERS}
        self._inputs = real_slots(len(self.INPUTS))
        self._state = real_slots(self.STATE_SIZE)  # changed in place: the output slots read it
        self._pack_state = packer(self._state)
        self._fallen = flag_slots(1)
        self._model = self._physics(self.params)
        self._failure: str | None = None
        self._dirty = True
        for spec in self.PARAMETERS:
            self.register_parameter(spec, lambda name=spec.name: self.params[name],
                                    lambda v, name=spec.name: self._set_parameter(name, v))
        for i, (name, unit, description) in enumerate(self.INPUTS):
            self.register_slot(name, self._inputs, i, Fmi2Causality.input, description, unit)
        for name, unit, index, description in self.OUTPUTS:
            self.register_slot(name, self._state, index, Fmi2Causality.output, description, unit)
        self.register_flag("fallen", self._fallen, 0, self.FALLEN_DESCRIPTION)

    # --- what a plant says ----------------------------------------------------------------------------
    def _physics(self, params: Mapping[str, float]):  # pragma: no cover - each plant says it
        """The model object `_advance` takes, from valid parameter values."""
        raise NotImplementedError

    def _advance(self, t: float, state: Sequence[float], inputs: Sequence[float], model, h: float,
                 max_step: float) -> tuple:  # pragma: no cover
        raise NotImplementedError

    def _initial_state(self, params: Mapping[str, float]) -> tuple:  # pragma: no cover
        raise NotImplementedError

    def _is_fallen(self, state: Sequence[float], params: Mapping[str, float]) -> bool:  # pragma: no cover
        raise NotImplementedError

    def _extra_problems(self, params: Mapping[str, float]) -> list[str]:
        """Checks that relate several parameters (none by default)."""
        return []

    # --- the FMI side ---------------------------------------------------------------------------------
    def _set_parameter(self, name: str, value: float) -> None:
        self.params[name] = value
        self._dirty = True  # checked and applied at the next exitInitializationMode or doStep
        self._update_fallen()

    def _update_fallen(self) -> None:
        """The 'fallen' output follows the state and the limit parameters (a NaN limit counts as not fallen)."""
        self._fallen[0] = int(self._is_fallen(self._state, self.params))

    def _apply_parameters(self) -> list[str]:
        problems = [str(p) for p in check_values(self.PARAMETERS, self.params)]
        problems = problems or self._extra_problems(self.params)
        self._dirty = bool(problems)
        if not problems:
            self._model = self._physics(self.params)
        return problems

    def exit_initialization_mode(self):
        problems = self._apply_parameters()
        if problems:
            self._failure = "; ".join(problems)
            return self._fail(self._failure)
        fill(self._state, self._initial_state(self.params))
        self._update_fallen()
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            return self._fail(f"not initialised: {self._failure}")
        if self._dirty:  # a tunable parameter changed since the last step
            problems = self._apply_parameters()
            if problems:
                return self._fail(f"at t = {current_time:g} s: " + "; ".join(problems))
        if not math.isfinite(sum(self._inputs)):  # rare: name the culprit (a finite sum means finite terms)
            for (name, _, _), v in zip(self.INPUTS, self._inputs):
                if not math.isfinite(v):
                    return self._fail(f"at t = {current_time:g} s: input {name} = {v!r} is not finite "
                                      "(state kept from the last good step)")
        if not (math.isfinite(step_size) and step_size > 0.0):
            return self._fail(f"at t = {current_time:g} s: communication step {step_size!r} must be positive")
        max_step = self.params["max_internal_step_s"]
        if step_size > MAX_SUBSTEPS * max_step:  # never stall a rig
            return self._fail(f"at t = {current_time:g} s: communication step {step_size!r} s would take more "
                              f"than {MAX_SUBSTEPS} RK4 substeps of max_internal_step_s")
        try:
            new = self._advance(current_time, self._state, self._inputs, self._model, step_size, max_step)
        except (ArithmeticError, ValueError) as err:  # math.sin(inf), overflow: the state left the floats
            return self._fail(f"at t = {current_time:g} s: the state became non-finite ({err}); "
                              "step refused, state kept from the last good step")
        if not math.isfinite(sum(new)):
            for (name, _, index, _) in self.OUTPUTS:
                if not math.isfinite(new[index]):
                    return self._fail(f"at t = {current_time:g} s: state {name} became {new[index]!r} "
                                      "(step refused, state kept from the last good step)")
        self._pack_state(*new)
        self._update_fallen()
        return True

    def _get_fmu_state(self) -> dict:
        return {"params": dict(self.params), "inputs": list(self._inputs), "state": list(self._state),
                "failure": self._failure}

    def _restore_state(self, state: dict) -> None:
        self.params = dict(state["params"])
        fill(self._inputs, state["inputs"])
        fill(self._state, state["state"])
        self._failure = state["failure"]
        self._apply_parameters()
        self._update_fallen()
