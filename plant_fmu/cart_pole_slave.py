"""pythonfmu slave CartPole: a thin FMI 2.0 co-simulation wrapper around hosmc.plant_fmu.dynamics.

Inputs are held over each communication step, which is split into equal RK4 substeps no longer than
max_internal_step_s, so any (variable) communication step works.
"""

import math

from pythonfmu import DefaultExperiment, Fmi2Causality

from ..fmu_common.slave import HosmcSlave, fill, flag_slots, packer, real_slots
from .dynamics import CartPoleParams, rk4_advance
from .parameters import PARAMETERS, PHYSICAL, check_parameters, default_values

MAX_SUBSTEPS = 1_000_000  # about 4 s of work: a larger communication step is refused, not ground through
INPUTS = [("F", "N", "Control force on the cart"), ("tau_d", "N.m", "Disturbance torque at the pivot"),
          ("F_d", "N", "Disturbance force on the cart")]
OUTPUTS = [("x_cart", "m", 0, "Cart position"), ("v_cart", "m/s", 1, "Cart velocity"),
           ("theta", "rad", 2, "Pole angle, 0 = upright, > 0 leaning towards -x"),
           ("omega", "rad/s", 3, "Pole angular rate d theta/dt")]


class CartPole(HosmcSlave):
    """Cart-pole with severe model uncertainty against the controllers' nominal model, and disturbance inputs."""

    author = "hosmc developers"
    description = ("Inverted pendulum on a cart (4 states, RK4), true-plant parameters of the hosmc benchmark; "
                   "the cart is not controlled and drifts")
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
        self.params = default_values()
        self._inputs = real_slots(len(INPUTS))
        self._state = real_slots(4)  # changed in place: the output slots read it
        self._pack_state = packer(self._state)
        self._fallen = flag_slots(1)
        self._plant = CartPoleParams()
        self._failure: str | None = None
        self._dirty = True
        for spec in PARAMETERS:
            self.register_parameter(spec, lambda name=spec.name: self.params[name],
                                    lambda v, name=spec.name: self._set_parameter(name, v))
        for i, (name, unit, description) in enumerate(INPUTS):
            self.register_slot(name, self._inputs, i, Fmi2Causality.input, description, unit)
        for name, unit, index, description in OUTPUTS:
            self.register_slot(name, self._state, index, Fmi2Causality.output, description, unit)
        self.register_flag("fallen", self._fallen, 0, "True when the angle magnitude exceeds fall_limit_rad")

    def _set_parameter(self, name: str, value: float) -> None:
        self.params[name] = value
        self._dirty = True  # checked and applied at the next exitInitializationMode or doStep
        self._update_fallen()

    def _update_fallen(self) -> None:
        """The 'fallen' output follows the state and fall_limit_rad (a NaN limit counts as not fallen)."""
        self._fallen[0] = int(abs(self._state[2]) > self.params["fall_limit_rad"])


    def _apply_parameters(self) -> list[str]:
        problems = check_parameters(self.params)
        self._dirty = bool(problems)
        if not problems:
            self._plant = CartPoleParams(**{name: self.params[name] for name in PHYSICAL})
        return problems

    def exit_initialization_mode(self):
        problems = self._apply_parameters()
        if problems:
            self._failure = "; ".join(problems)
            return self._fail(self._failure)
        p = self.params
        fill(self._state, (p["x_0_m"], p["v_0_m_s"], p["theta_0_rad"], p["omega_0_rad_s"]))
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
            for (name, _, _), v in zip(INPUTS, self._inputs):
                if not math.isfinite(v):
                    return self._fail(f"at t = {current_time:g} s: input {name} = {v!r} is not finite "
                                      "(state kept from the last good step)")
        if not (math.isfinite(step_size) and step_size > 0.0):
            return self._fail(f"at t = {current_time:g} s: communication step {step_size!r} must be positive")
        if step_size > MAX_SUBSTEPS * self.params["max_internal_step_s"]:  # never stall a rig
            return self._fail(f"at t = {current_time:g} s: communication step {step_size!r} s would take more "
                              f"than {MAX_SUBSTEPS} RK4 substeps of max_internal_step_s")
        try:
            new = rk4_advance(current_time, self._state, self._inputs, self._plant, step_size,
                              self.params["max_internal_step_s"])
        except (ArithmeticError, ValueError) as err:  # math.sin(inf), overflow: the state left the floats
            return self._fail(f"at t = {current_time:g} s: the state became non-finite ({err}); "
                              "step refused, state kept from the last good step")
        if not math.isfinite(sum(new)):
            for (name, _, index, _) in OUTPUTS:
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
