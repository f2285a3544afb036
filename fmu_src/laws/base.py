"""The base of every control law: the surface, saturation, finiteness checks and the state round trip.

Sampled-data contract (the same in-process and in the FMU): `step(x, yd, h)` reads the measured state
x = [y, y', ..., y^(n-1)] and the reference yd = [y_d, ..., y_d^(n)] at t_k, returns the control u_k to be
held over [t_k, t_k + h], and advances every internal state (surface filter, error integral, RBF weights,
uncertainty estimate) from t_k to t_k + h by forward Euler with the inputs held (zero-order hold).
While the actuator saturates, the error integral and the adaptation states are held (anti-windup by
conditional integration); the surface filter keeps running.

What a law declares (class attributes and class methods; parameters.py, `hosmc tune` and `hosmc compare`
collect them through the registry, so a new law is this module and one registry row):
- `own_parameters(n)`: the ParamSpec rows of the parameters it adds to the FMU (shared ones, such as the
  surface, the reaching gains and the nominal model, are the base table's in parameters.py);
- `problems(get, n)`: its checks that relate several parameters (`get(name)` gives a value);
- `search_space(r, values)`: the default space of `hosmc tune` (parameter: (low, high), log-scaled);
- `starting_gains`: its parameters in the comparison's table and matched comparison (laws that the paper's
  scenario files do not cover); `table_variants` / `matched_variants`: named variants of it there.

What a law implements (the hooks `step` calls, in this order):
- `_control(x, yd, e, s) -> Command`: the raw control and what the FMU shows of it;
- `_adapted(h, drive, u, pending, hold) -> object | None`: the law's own states after the step (a
  NamedTuple of the law's), computed but not stored, so that a non-finite result changes nothing;
- `_adapted_check(adapted) -> float`: a sum that is finite when every adapted state is;
- `_commit(adapted)`: store them; `_estimate()`: the uncertainty estimate the FMU outputs;
- `get_state()` / `set_state(state)`: the law's states added to the base's, as JSON-ready values.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from ...fmu_common.parameters import ParameterProblem, ParamSpec, power_problems  # noqa: F401 (for the laws)
from ..nominal import nominal_model_from_values
from ..parameters import R_MAX, SURFACE_ZETA, default_values, surface_coefficients, validate
from ..surface import SlidingSurface


class ControllerError(ValueError):
    """An input, parameter or internal state the controller refuses; `variable` names the culprit."""

    def __init__(self, variable: str, value: object, reason: str):
        super().__init__(f"{variable} = {value!r}: {reason}")
        self.variable, self.value, self.reason = variable, value, reason


class ParameterError(ControllerError):
    """A set of parameter values the controller refuses: every problem, the first named by the fields."""

    def __init__(self, problems):
        first = problems[0]
        ValueError.__init__(self, "; ".join(str(p) for p in problems))
        self.variable, self.value, self.reason, self.problems = first.name, first.value, first.reason, problems


def checked(values: Mapping[str, float], n: int) -> None:
    """The one validation of a parameter set (at construction, at a retune): ParameterError if any problem."""
    problems = validate(values, n)
    if problems:
        raise ParameterError(problems)


class ControlOutput(NamedTuple):
    """What one sample yields: the held control and the diagnostics the FMU exposes."""

    u: float
    e: float
    sigma: float
    s: tuple[float, ...]  # s, s', ..., s^(r-1)
    drive: float  # the variable the reaching law acts on: s^(r-1), or zeta in the zeta variant
    f_hat: float
    g_hat: float
    varsigma_hat: float
    saturated: bool


class Command(NamedTuple):
    """What a law's `_control` returns: the raw control (before saturation) and its parts."""

    u_raw: float
    drive: float
    f_est: float  # the f the law cancels (f_hat, f_n, the observer's estimate)
    g_est: float  # the g it divides by
    pending: Any = None  # what the law's `_adapted` needs from this sample (ARBFNN: the activations)


def _check_inputs(x: Sequence[float], yd: Sequence[float]) -> None:
    if math.isfinite(sum(x) + sum(yd)):  # the common case in one test; a finite sum means finite terms
        return
    for name, values in (("x", x), ("yd", yd)):
        for i, v in enumerate(values):
            if not math.isfinite(v):
                raise ControllerError(f"{name}[{i + 1}]", v, "input is not finite")


def sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def root(v: float) -> float:
    """|v|^(1/2) sign(v): the super-twisting's continuous part."""
    return math.copysign(math.sqrt(abs(v)), v) if v else 0.0


SURFACE_SPACE = {"surface_pole": (0.2, 20.0)}  # the surface by its pole: the one knob a control engineer turns
# an extended-state observer's bandwidth: omega_0 h <= 1 at a 2 ms step, beyond which the Euler observer rings and
# the loop fails at 2 ms (every ESO-STA winner of issue #28's check above 549 1/s did)
ESO_BANDWIDTH_SPACE = (5.0, 500.0)


def reaching_space(r: int) -> dict[str, tuple[float, float]]:
    """The reaching gains k_1..k_r of the sliding-mode laws' search spaces."""
    return {f"k_{i}": (1.0, 5000.0) for i in range(1, r + 1)}


def twisting_space(r: int) -> dict[str, tuple[float, float]]:
    """The super-twisting gains (root gain k_r, integral gain sta_beta)."""
    return {f"k_{r}": (0.1, 500.0), "sta_beta": (0.1, 5000.0)}


class Controller:
    """Common part of the laws (see the module docstring for what a law declares and implements)."""

    law = 0
    starting_gains: dict = {}
    table_variants: dict = {}
    matched_variants: dict = {}

    @classmethod
    def own_parameters(cls, n: int) -> list[ParamSpec]:
        return []

    @classmethod
    def problems(cls, get, n: int) -> list[ParameterProblem]:
        return []

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        return {**SURFACE_SPACE, **reaching_space(r)}

    def __init__(self, n: int, values: Mapping[str, float] | None = None):
        merged = default_values(n)
        merged.update(values or {})
        checked(merged, n)
        self.n, self.r = n, int(merged["r"])
        self.values = merged
        self.surface = SlidingSurface(n, self.r, *surface_coefficients(merged, n), self._alphas(merged))
        self._setup(merged)

    @staticmethod
    def _alphas(v: Mapping[str, float]) -> list[float]:
        return [v[f"alpha_{j}"] for j in range(R_MAX - 1)]

    def _setup(self, v: Mapping[str, float]) -> None:
        """Read the gains (again after a change of a tunable parameter)."""
        self.k = [v[f"k_{i}"] for i in range(1, R_MAX + 1)]
        self.eps2 = v["eps"] ** 2
        self.u_max = v["u_max"]
        self.g_min, self.g_max = v["g_min"], v["g_max"]
        self.model = nominal_model_from_values(v)
        r, lc = self.r, v["zeta_pole"]  # (p + lambda_c)^(r-1) = sum c_i p^i, computed once, not per step
        self.zeta_coefficients = [math.comb(r - 1, i) * lc ** (r - 1 - i) for i in range(r - 1)]

    def retune(self, values: Mapping[str, float]) -> None:
        """Apply changed tunable gains, keeping the state; refuses an invalid set as a whole."""
        merged = dict(self.values)
        merged.update(values)
        checked(merged, self.n)
        self.values = merged
        self.surface.retune(*surface_coefficients(merged, self.n), self._alphas(merged))
        self._setup(merged)

    def bounded_gain(self, x: Sequence[float]) -> float:
        """The nominal g_n(x), kept within [g_min, g_max] (what the model-based laws divide by)."""
        return min(self.g_max, max(self.g_min, self.model.g(x)))

    # --- the reaching terms shared by the sliding-mode laws --------------------------------------------
    def _cross_term(self, s: Sequence[float]) -> float:
        """Bounded R = C s^(r-1) / ((s^(r-1))^2 + eps^2), C = sum_{i=0}^{r-3} k_{i+1} s^(i) s^(i+1)."""
        r = self.r
        if r < 3:
            return 0.0
        c = sum(self.k[i] * s[i] * s[i + 1] for i in range(r - 2))
        top = s[r - 1]
        return c * top / (top * top + self.eps2)

    def _zeta(self, s: Sequence[float]) -> tuple[float, float]:
        """zeta = s^(r-1) + sum c_i s^(i) and sum c_i s^(i+1), with (p + lambda_c)^(r-1) = sum c_i p^i."""
        zeta, dz = s[self.r - 1], 0.0
        for i, c in enumerate(self.zeta_coefficients):
            zeta += c * s[i]
            dz += c * s[i + 1]
        return zeta, dz

    def _reaching(self, s: Sequence[float], switching) -> tuple[float, float]:
        """(drive, reaching terms subtracted from N - f_est): the paper's law, or the zeta variant."""
        r, k = self.r, self.k
        if self.values["surface_variant"] == SURFACE_ZETA:
            zeta, dz = self._zeta(s)
            return zeta, dz + k[r - 1] * switching(zeta)
        top = s[r - 1]
        terms = k[r - 1] * switching(top) + self._cross_term(s)
        if r >= 2:
            terms += k[r - 2] * s[r - 2]
        return top, terms

    # --- one sample -------------------------------------------------------------------------------------
    def step(self, x: Sequence[float], yd: Sequence[float], h: float) -> ControlOutput:
        """u_k from the inputs at t_k, then every state advanced to t_k + h (see the module docstring)."""
        _check_inputs(x, yd)
        if not (math.isfinite(h) and h >= 0.0):
            raise ControllerError("step_size", h, "must be finite and non-negative")
        surface = self.surface
        e = surface.errors(x, yd)
        sigma, s = surface.evaluate(e)
        u_raw, drive, f_est, g_est, pending = self._control(x, yd, e, s)
        if not math.isfinite(u_raw):
            raise ControllerError("u", u_raw, "the control law produced a non-finite value")
        saturated = abs(u_raw) > self.u_max
        u = max(-self.u_max, min(self.u_max, u_raw))
        integral, z = surface.advanced(h, e[0], s, hold_integral=saturated)
        adapted = self._adapted(h, drive, u, pending, hold=saturated)
        check = integral + sum(z) + (self._adapted_check(adapted) if adapted is not None else 0.0)
        if not math.isfinite(check):
            raise ControllerError("state", check, "an internal state became non-finite; the step is refused")
        surface.commit(integral, z)
        if adapted is not None:
            self._commit(adapted)
        return ControlOutput(u, e[0], sigma, tuple(s), drive, f_est, g_est, self._estimate(), saturated)

    def _control(self, x, yd, e, s) -> Command:  # pragma: no cover - every law has its own
        raise NotImplementedError

    def _adapted(self, h: float, drive: float, u: float, pending, hold: bool):
        return None  # a law without states of its own

    def _adapted_check(self, adapted) -> float:
        return 0.0

    def _commit(self, adapted) -> None:
        pass

    def _estimate(self) -> float:
        return 0.0

    # --- state ------------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Every internal state as plain JSON-ready values (copies: later steps do not alter them)."""
        return {"integral": self.surface.integral, "z": list(self.surface.z)}

    def set_state(self, state: Mapping) -> None:
        z = [float(v) for v in state["z"]]
        if len(z) != self.r - 1:
            raise ControllerError("state.z", len(z), f"expected {self.r - 1} filter states")
        self.surface.commit(float(state["integral"]), z)
