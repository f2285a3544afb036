"""pythonfmu slave ArbfnnHosmc: a thin FMI 2.0 co-simulation wrapper around hosmc.fmu_src.laws.

The system order n is structural (it fixes the number of ports); `hosmc build --n N` sets it by rewriting
the default of `__init__`'s n. Errors are logged with the FMI logger (naming the variable) and the call
returns False, which the hosmc binary reports as fmi2Error.
"""


from pythonfmu import DefaultExperiment, Fmi2Causality
from pythonfmu.enums import Fmi2Status

from ..fmu_common.slave import HosmcSlave, fill, flag_slots, packer, real_slots
from .laws import ControllerError, ControlOutput, load_all, make_controller
from .parameters import R_MAX, default_values, parameter_specs

load_all()  # every law imported while the FMU's folder exists (laws/__init__.py says why)

LONG_STEP_S = 0.1  # a sampling period beyond which the law is warned about once (its stability needs k_r g h < 2)
_ZERO_OUTPUT = ControlOutput(0.0, 0.0, 0.0, (0.0,) * R_MAX, 0.0, 0.0, 0.0, 0.0, False)
_OUTPUTS = [("u", "Control input, held over the step (saturated to u_max)"),
            ("e", "Tracking error e = y - y_d at the step's start"),
            ("sigma", "Right-hand side of eq. 4: sigma = e^(n-1) + sum lambda_i e^(i) + lambda_I int e")] + \
    [(f"s_{j}", f"Sliding variable s^({j}) (0 when j >= r)") for j in range(R_MAX)] + \
    [("drive", "Variable the reaching law acts on: s^(r-1), or zeta"),
     ("f_hat", "Estimated f: W_f' Psi (ARBFNN) or nominal f_n (DROSMC)"),
     ("g_hat", "Estimated g: g_0 + W_g' Psi (ARBFNN) or g_n (DROSMC)"),
     ("varsigma_hat", "Estimated lumped uncertainty (eq. 39), or the law's own estimate (v, ESO)")]


class ArbfnnHosmc(HosmcSlave):
    """Adaptive RBF-neural-network r-th order sliding-mode controller (with DROSMC and PID baselines)."""

    author = "hosmc developers"
    description = ("ARBFNN-CROSMC r-th order sliding-mode controller for n-th order SISO plants, with the DROSMC "
                   "(eq. 18) and PID baselines; sampled: u(t_k) from the inputs at t_k, held over the step")
    version = "0.1.0"

    def __init__(self, n: int = 2, **kwargs):
        super().__init__(**kwargs)
        self.n = n
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
        self.params = default_values(n)
        self._x = real_slots(n)
        self._yd = real_slots(n + 1)
        self._out = _ZERO_OUTPUT
        self._published = real_slots(len(_OUTPUTS))  # the outputs as floats, what get_real reads
        self._pack_outputs = packer(self._published)
        self._saturated = flag_slots(1)
        self._pending: dict[str, float] = {}
        self._failure: str | None = None
        self._warned_long_step = False
        self.controller = None
        for spec in parameter_specs(n):
            self._register_parameter(spec)
        for i in range(n):
            self._register_input(f"x[{i + 1}]", self._x, i, f"Measured state y^({i}) (d^{i}y/dt^{i})")
        for i in range(n + 1):
            self._register_input(f"yd[{i + 1}]", self._yd, i, f"Reference derivative y_d^({i})")
        for index, (name, description) in enumerate(_OUTPUTS):
            self.register_slot(name, self._published, index, Fmi2Causality.output, description)
        self.register_flag("saturated", self._saturated, 0, "True when u was clipped to +-u_max at the last step")

    # --- registration -------------------------------------------------------------------------------
    def _register_parameter(self, spec) -> None:
        def setter(value, name=spec.name):  # a tunable change while stepping applies at the next step
            if self.controller is None:
                self.params[name] = value
            else:
                self._pending[name] = value

        self.register_parameter(spec, lambda name=spec.name: self._pending.get(name, self.params[name]), setter)

    def _register_input(self, name: str, store, index: int, description: str) -> None:
        self.register_slot(name, store, index, Fmi2Causality.input, description)

    def _publish(self, out: ControlOutput) -> None:
        self._out = out
        s = out.s + (0.0,) * (R_MAX - len(out.s))
        self._pack_outputs(out.u, out.e, out.sigma, *s, out.drive, out.f_hat, out.g_hat, out.varsigma_hat)
        self._saturated[0] = int(out.saturated)

    # --- FMI callbacks ------------------------------------------------------------------------------

    def exit_initialization_mode(self):
        try:  # the parameters are validated once, by the controller (laws/base.py `checked`)
            self.controller = make_controller(self.n, self.params)
        except (ControllerError, ArithmeticError, ValueError) as err:
            self._failure = str(err)
            return self._fail(self._failure)
        return True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failure is not None:
            return self._fail(f"not initialised: {self._failure}")
        if self.controller is None:
            return self._fail("doStep called before exitInitializationMode")
        if step_size > LONG_STEP_S and not self._warned_long_step:
            self._warned_long_step = True
            self.log(f"{self.instance_name}: at t = {current_time:g} s: a communication step of {step_size:g} s is far "
                     f"beyond what a sampled sliding-mode law is made for (above {LONG_STEP_S:g} s; its sampled-data "
                     "stability needs roughly k_r g h < 2, 1-2 ms for the paper's gains); the step is taken, and "
                     "this is said once", Fmi2Status.warning)
        if self._pending:
            changes, self._pending = self._pending, {}
            try:
                self.controller.retune(changes)
            except ControllerError as err:
                return self._fail(f"parameter {err.variable} = {err.value!r} refused at t = {current_time:g}: "
                                  f"{err.reason} (previous values kept)")
            self.params.update(changes)
        try:
            self._publish(self.controller.step(self._x, self._yd, step_size))
        except ControllerError as err:
            return self._fail(f"at t = {current_time:g} s: {err} (state and output kept from the last good step)")
        except (ArithmeticError, ValueError) as err:  # an overflow inside the law: refused like a bad input
            return self._fail(f"at t = {current_time:g} s: the control law failed ({err!r}); state and output "
                              "kept from the last good step")
        return True

    # --- state: the registered variables and every internal array ----------------------------------
    def _get_fmu_state(self) -> dict:
        return {"params": dict(self.params), "pending": dict(self._pending), "x": list(self._x),
                "yd": list(self._yd), "out": self._out._asdict(), "failure": self._failure,
                "controller": None if self.controller is None else self.controller.get_state()}

    def _restore_state(self, state: dict) -> None:
        self.params = dict(state["params"])
        self._pending = dict(state["pending"])
        fill(self._x, state["x"])
        fill(self._yd, state["yd"])
        out = dict(state["out"])
        out["s"] = tuple(out["s"])
        self._publish(ControlOutput(**out))
        self._failure = state["failure"]
        if state["controller"] is None:
            self.controller = None
        else:
            if self.controller is None:
                self.controller = make_controller(self.n, self.params)
            else:
                self.controller.retune(dict(self.params))
            self.controller.set_state(state["controller"])
