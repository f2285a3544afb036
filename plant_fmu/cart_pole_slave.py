"""pythonfmu slave CartPole: a thin FMI 2.0 co-simulation wrapper around plant_fmu.dynamics.

Inputs are held over each communication step, which is split into equal RK4 substeps no longer than
max_internal_step_s, so any (variable) communication step works.
"""

import math

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Variability, Real

from fmu_src.slave_base import HosmcSlave, fill, flag_slots, packer, real_slots
from plant_fmu.dynamics import CartPoleParams, rk4_advance

# name, default, unit, min, min exclusive, description
PARAMETERS = [
    ("cart_mass_kg", 1.3, "kg", 0.0, True, "Cart mass m_c (true plant: nominal 1 kg + 30 %)"),
    ("pole_mass_kg", 0.25, "kg", 0.0, True, "Pole mass m (true plant: nominal 0.1 kg + 150 %)"),
    ("half_length_m", 0.6, "m", 0.0, True, "Pole half-length l (true plant: nominal 0.5 m + 20 %)"),
    ("gravity_m_s2", 9.8, "m/s2", 0.0, False, "Gravitational acceleration g0"),
    ("pivot_damping_N_m_s", 0.02, "N.m.s/rad", 0.0, False, "Pivot damping b_p (unmodelled by the nominal model)"),
    ("cart_friction_N_s_m", 0.0, "N.s/m", 0.0, False, "Viscous cart friction b_c"),
    ("theta_0_rad", 0.1, "rad", None, False, "Initial pole angle (0 = upright)"),
    ("omega_0_rad_s", 0.0, "rad/s", None, False, "Initial pole angular rate"),
    ("x_0_m", 0.0, "m", None, False, "Initial cart position"),
    ("v_0_m_s", 0.0, "m/s", None, False, "Initial cart velocity"),
    ("max_internal_step_s", 0.001, "s", 0.0, True, "Longest RK4 substep inside a communication step"),
    ("fall_limit_rad", math.pi / 2, "rad", 0.0, True, "Angle magnitude beyond which the output 'fallen' is true"),
]
MAX_SUBSTEPS = 1_000_000  # about 4 s of work: a larger communication step is refused, not ground through
PHYSICAL = ("cart_mass_kg", "pole_mass_kg", "half_length_m", "gravity_m_s2", "pivot_damping_N_m_s",
            "cart_friction_N_s_m")
INPUTS = [("F", "N", "Control force on the cart"), ("tau_d", "N.m", "Disturbance torque at the pivot"),
          ("F_d", "N", "Disturbance force on the cart")]
OUTPUTS = [("x_cart", "m", 0, "Cart position"), ("v_cart", "m/s", 1, "Cart velocity"),
           ("theta", "rad", 2, "Pole angle, 0 = upright, > 0 leaning towards -x"),
           ("omega", "rad/s", 3, "Pole angular rate d theta/dt")]


def check_parameters(values: dict) -> list[str]:
    """Why each invalid parameter is refused (empty when all are usable)."""
    problems = []
    for name, _, _, low, exclusive, _ in PARAMETERS:
        v = values[name]
        if not math.isfinite(v):
            problems.append(f"parameter {name} = {v!r} is invalid: not finite")
        elif low is not None and (v < low or (exclusive and v == low)):
            problems.append(f"parameter {name} = {v!r} is invalid: must be {'>' if exclusive else '>='} {low:g}")
    return problems


class CartPole(HosmcSlave):
    """Cart-pole with severe model uncertainty against the controllers' nominal model, and disturbance inputs."""

    author = "hosmc developers"
    description = ("Inverted pendulum on a cart (4 states, RK4), true-plant parameters of the hosmc benchmark; "
                   "the cart is not controlled and drifts")
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
        self.params = {name: default for name, default, *_ in PARAMETERS}
        self.variable_meta: dict[str, dict] = {}
        self._inputs = real_slots(len(INPUTS))
        self._state = real_slots(4)  # changed in place: the output slots read it
        self._pack_state = packer(self._state)
        self._fallen = flag_slots(1)
        self._plant = CartPoleParams()
        self._failure: str | None = None
        self._dirty = True
        for name, default, unit, low, _, description in PARAMETERS:
            tunable = name in PHYSICAL or name in ("max_internal_step_s", "fall_limit_rad")
            self.register_variable(Real(
                name, causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed, description=description,
                getter=lambda name=name: self.params[name], setter=lambda v, name=name: self._set_parameter(name, v)))
            self.variable_meta[name] = {"unit": unit, "min": low, "max": None}
        for i, (name, unit, description) in enumerate(INPUTS):
            self.register_slot(name, self._inputs, i, Fmi2Causality.input, description)
            self.variable_meta[name] = {"unit": unit, "min": None, "max": None}
        for name, unit, index, description in OUTPUTS:
            self.register_slot(name, self._state, index, Fmi2Causality.output, description)
            self.variable_meta[name] = {"unit": unit, "min": None, "max": None}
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
