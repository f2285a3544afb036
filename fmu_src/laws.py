"""The three control laws behind one interface: ARBFNN-CROSMC, DROSMC (eq. 18) and PID.

Sampled-data contract (the same in-process and in the FMU): `step(x, yd, h)` reads the measured state
x = [y, y', ..., y^(n-1)] and the reference yd = [y_d, ..., y_d^(n)] at t_k, returns the control u_k to be
held over [t_k, t_k + h], and advances every internal state (surface filter, error integral, RBF weights,
uncertainty estimate) from t_k to t_k + h by forward Euler with the inputs held (zero-order hold).
While the actuator saturates, the error integral and the adaptation states are held (anti-windup by
conditional integration); the surface filter keeps running.
"""
from __future__ import annotations

import math
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from .nominal import nominal_model_from_values
from .parameters import (LAW_ARBFNN, LAW_DROSMC, LAW_ESO_STA, LAW_PID, LAW_QC, LAW_STA, LEAKAGE_E, R_MAX,
                         SURFACE_ZETA,
                         default_values, surface_coefficients, validate)
from .rbf import RbfLayer
from .surface import SlidingSurface

_add = np.add.reduce  # what ndarray.sum() calls, without its Python-level wrapper: the same sum, 0.4 us sooner


class ControllerError(ValueError):
    """An input, parameter or internal state the controller refuses; `variable` names the culprit."""

    def __init__(self, variable: str, value: object, reason: str):
        super().__init__(f"{variable} = {value!r}: {reason}")
        self.variable, self.value, self.reason = variable, value, reason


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


def _check_inputs(x: Sequence[float], yd: Sequence[float]) -> None:
    if math.isfinite(sum(x) + sum(yd)):  # the common case in one test; a finite sum means finite terms
        return
    for name, values in (("x", x), ("yd", yd)):
        for i, v in enumerate(values):
            if not math.isfinite(v):
                raise ControllerError(f"{name}[{i + 1}]", v, "input is not finite")


class Controller:
    """Common part of the laws: the surface, saturation, finiteness checks and the state round trip."""

    law = 0

    def __init__(self, n: int, values: Mapping[str, float] | None = None):
        merged = default_values(n)
        merged.update(values or {})
        problems = validate(merged, n)
        if problems:
            p = problems[0]
            raise ControllerError(p.name, p.value, p.reason)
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
        problems = validate(merged, self.n)
        if problems:
            p = problems[0]
            raise ControllerError(p.name, p.value, p.reason)
        self.values = merged
        self.surface.retune(*surface_coefficients(merged, self.n), self._alphas(merged))
        self._setup(merged)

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

    def _control(self, x, yd, e, s):  # pragma: no cover - abstract
        raise NotImplementedError

    def _adapted(self, h, drive, u, pending, hold):
        return None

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


class ArbfnnController(Controller):
    """ARBFNN-CROSMC: u = [N - f_hat - k_{r-1} s^(r-2) - k_r s^(r-1) - R - varsigma_hat] / g_hat.

    f_hat = W_f' Psi(x), g_hat = g_0 + W_g' Psi(x) with g_0 the nominal g_n(0); W_g is projected so that
    g_min <= g_hat <= g_max for every x. Adaptation (docs/control-laws.md, from V of eq. 32 with e = y - y_d):
    dW_f/dt = drive Psi / gamma_f, dW_g/dt = drive Psi u / gamma_g, d varsigma_hat/dt = drive / gamma_delta.
    """

    law = LAW_ARBFNN

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.g_prior = self.model.g0_prior
        self.inv_gamma = (1.0 / v["gamma_f"], 1.0 / v["gamma_g"], 1.0 / v["gamma_delta"])
        self.leakage, self.leakage_gain = int(v["leakage"]), v["leakage_gain"]
        if not hasattr(self, "rbf"):  # the layout is structural: fixed after the first setup
            inputs = int(v["rbf_inputs"])
            self.rbf = RbfLayer([v[f"rbf_lo[{i}]"] for i in range(1, inputs + 1)],
                                [v[f"rbf_hi[{i}]"] for i in range(1, inputs + 1)], int(v["rbf_per_dim"]),
                                v["rbf_width"])
            self.weights = np.zeros((2, self.rbf.size))  # rows W_f and W_g: one product gives f_hat, g_hat
            self.varsigma_hat = 0.0
            self._rates = np.zeros((2, 1))

    @property
    def w_f(self) -> np.ndarray:
        return self.weights[0]

    @property
    def w_g(self) -> np.ndarray:
        return self.weights[1]

    def _control(self, x, yd, e, s):
        psi = self.rbf.activations(x)
        f_hat, g_part = (self.weights @ psi).tolist()
        g_hat = self.g_prior + g_part
        n_term = self.surface.shared_term(e, s, yd[self.n])
        drive, reaching = self._reaching(s, float)
        u_raw = (n_term - f_hat - reaching - self.varsigma_hat) / g_hat
        return u_raw, drive, f_hat, g_hat, psi

    def _adapted(self, h, drive, u, psi, hold):
        if hold:
            return (self.weights, self.varsigma_hat)
        a_f, a_g, a_d = self.inv_gamma
        rates = self._rates
        rates[0, 0], rates[1, 0] = h * drive * a_f, h * drive * u * a_g
        weights = self.weights + rates * psi
        vh = self.varsigma_hat + h * drive * a_d
        if self.leakage:  # dW/dt = (adaptation law) - rate W; rate = gain (sigma-mod.) or gain |drive| (e-mod.)
            rate = h * self.leakage_gain * (abs(drive) if self.leakage == LEAKAGE_E else 1.0)
            weights -= rate * self.weights
            vh -= rate * self.varsigma_hat
        row = weights[1]
        projected = self._project(row)
        if projected is not row:  # scaled back: copy it in (untouched, it is already there)
            weights[1] = projected
        return (weights, vh)

    def _project(self, w_g: np.ndarray) -> np.ndarray:
        """Keep g_min <= g_0 + W_g' Psi <= g_max for every x.

        Since 0 < psi_l <= 1, W_g' Psi lies between the sum of the negative and the sum of the positive
        weights; scaling each part back to its bound keeps the whole set inside, for every x.
        """
        room_up, room_down = self.g_max - self.g_prior, self.g_min - self.g_prior
        total, size = float(_add(w_g)), float(_add(np.abs(w_g)))
        pos, neg = 0.5 * (size + total), 0.5 * (total - size)  # the sums of the positive and negative parts
        if pos > room_up or neg < room_down:
            w_g = w_g.copy()
            if pos > room_up:
                w_g[w_g > 0.0] *= room_up / pos
            if neg < room_down:
                w_g[w_g < 0.0] *= room_down / neg
        return w_g

    def _adapted_check(self, adapted) -> float:
        return float(_add(adapted[0], None)) + adapted[1]

    def _commit(self, adapted) -> None:
        self.weights, self.varsigma_hat = adapted

    def _estimate(self) -> float:
        return self.varsigma_hat

    def get_state(self) -> dict:
        state = super().get_state()
        state.update(W_f=self.w_f.tolist(), W_g=self.w_g.tolist(), varsigma_hat=self.varsigma_hat)
        return state

    def set_state(self, state: Mapping) -> None:
        weights = np.array([state["W_f"], state["W_g"]], dtype=float)
        if weights.shape != (2, self.rbf.size):
            raise ControllerError("state.W_f", weights.shape, f"expected 2 x {self.rbf.size} weights")
        super().set_state(state)
        self.weights, self.varsigma_hat = weights, float(state["varsigma_hat"])


class DrosmcController(Controller):
    """DROSMC (eq. 18): u = [N - f_n - k_{r-1} s^(r-2) - k_r sign(s^(r-1)) - R] / g_n, g_n kept in bounds."""

    law = LAW_DROSMC

    def _control(self, x, yd, e, s):
        f_n = self.model.f(x)
        g_n = min(self.g_max, max(self.g_min, self.model.g(x)))
        drive, reaching = self._reaching(s, _sign)
        u_raw = (self.surface.shared_term(e, s, yd[self.n]) - f_n - reaching) / g_n
        return u_raw, drive, f_n, g_n, None


class PidController(Controller):
    """PID on the same error: u = -(kp e + ki I + kd e'), e = y - y_d (stabilising for g > 0)."""

    law = LAW_PID

    def _control(self, x, yd, e, s):
        v = self.values
        de = e[1] if self.n > 1 else 0.0
        u_raw = -(v["kp"] * e[0] + v["ki"] * self.surface.integral + v["kd"] * de)
        return u_raw, s[self.r - 1], 0.0, 0.0, None


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def _root(v: float) -> float:
    """|v|^(1/2) sign(v): the super-twisting's continuous part."""
    return math.copysign(math.sqrt(abs(v)), v) if v else 0.0


class StaController(Controller):
    """Super-twisting (Levant 1993) on the drive (s^(r-1), or zeta), with the nominal model cancelled:
    u = [N - f_n - (k_{r-1} s^(r-2)) - k_r |drive|^(1/2) sign(drive) - R - v] / g_n, v' = sta_beta sign(drive).
    v is integrated with the communication step (forward Euler, held while saturated)."""

    law = LAW_STA

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.sta_beta = v["sta_beta"]
        if not hasattr(self, "v_sta"):
            self.v_sta = 0.0

    def _lumped_estimate(self, x) -> float:
        return self.model.f(x)

    def _gain(self, x) -> float:
        return min(self.g_max, max(self.g_min, self.model.g(x)))

    def _control(self, x, yd, e, s):
        drive, reaching = self._reaching(s, _root)
        f_est, g_est = self._lumped_estimate(x), self._gain(x)
        u_raw = (self.surface.shared_term(e, s, yd[self.n]) - f_est - reaching - self.v_sta) / g_est
        return u_raw, drive, f_est, g_est, None

    def _adapted(self, h, drive, u, pending, hold):
        return (self.v_sta if hold else self.v_sta + h * self.sta_beta * _sign(drive),)

    def _adapted_check(self, adapted) -> float:
        return adapted[0]

    def _commit(self, adapted) -> None:
        self.v_sta = adapted[0]

    def _estimate(self) -> float:
        return self.v_sta

    def get_state(self) -> dict:
        return {**super().get_state(), "v_sta": self.v_sta}

    def set_state(self, state: Mapping) -> None:
        super().set_state(state)
        self.v_sta = float(state["v_sta"])


class EsoStaController(StaController):
    """Super-twisting with an extended-state observer (Han, Gao) estimating the lumped disturbance
    d = y^(n) - b0 u: observer states z_1..z_n ~ y..y^(n-1), z_{n+1} ~ d, error poles all at -eso_bandwidth,
    driven by the measured y only, b0 = the nominal g_n(0). u = [N - z_{n+1} - reaching - v] / b0."""

    law = LAW_ESO_STA

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        w = v["eso_bandwidth"]
        self.eso_gains = [math.comb(self.n + 1, i) * w ** i for i in range(1, self.n + 2)]
        self.b0 = self.model.g0_prior
        if not hasattr(self, "z_eso"):
            self.z_eso = [0.0] * (self.n + 1)
            self._eso_started = False

    def _lumped_estimate(self, x) -> float:
        if not self._eso_started:  # start the observer on the first measurement, d = 0
            self.z_eso = list(x[: self.n]) + [0.0]
            self._eso_started = True
        return self.z_eso[self.n]

    def _gain(self, x) -> float:
        return self.b0

    def _adapted(self, h, drive, u, pending, hold):
        (v_sta,) = super()._adapted(h, drive, u, pending, hold)
        z, n = self.z_eso, self.n
        innovation = self._y - z[0]
        new = [z[i] + h * (z[i + 1] + self.eso_gains[i] * innovation) for i in range(n)]
        new[n - 1] += h * self.b0 * u
        new.append(z[n] + h * self.eso_gains[n] * innovation)
        return (v_sta, new)

    def step(self, x, yd, h):
        self._y = x[0] if math.isfinite(x[0]) else 0.0
        return super().step(x, yd, h)

    def _adapted_check(self, adapted) -> float:
        return adapted[0] + sum(adapted[1])

    def _commit(self, adapted) -> None:
        self.v_sta, self.z_eso = adapted

    def get_state(self) -> dict:
        return {**super().get_state(), "z_eso": list(self.z_eso), "eso_started": self._eso_started}

    def set_state(self, state: Mapping) -> None:
        super().set_state(state)
        self.z_eso, self._eso_started = [float(v) for v in state["z_eso"]], bool(state["eso_started"])


class QuasiContinuousController(Controller):
    """Levant's quasi-continuous sliding-mode controller (2005) of order n on sigma = e, with the nominal
    model cancelled: u = [y_d^(n) - f_n - qc_alpha Psi_{n-1}(e, ..., e^(n-1))] / g_n, where
    Psi_0 = sign(e); n = 2: Psi_1 = (e' + |e|^(1/2) sign e) / (|e'| + |e|^(1/2));
    n = 3: Psi_2 = [e'' + 2 (|e'| + |e|^(2/3))^(-1/2) (e' + |e|^(2/3) sign e)]
                   / [|e''| + 2 (|e'| + |e|^(2/3))^(1/2)]  (0/0 taken as 0). Continuous except at e = e' = 0."""

    law = LAW_QC

    def _control(self, x, yd, e, s):
        psi = _quasi_continuous(e)
        f_n = self.model.f(x)
        g_n = min(self.g_max, max(self.g_min, self.model.g(x)))
        u_raw = (yd[self.n] - f_n - self.values["qc_alpha"] * psi) / g_n
        return u_raw, psi, f_n, g_n, None


def _quasi_continuous(e: Sequence[float]) -> float:
    if len(e) == 1:
        return _sign(e[0])
    if len(e) == 2:
        root = math.sqrt(abs(e[0]))
        den = abs(e[1]) + root
        return (e[1] + math.copysign(root, e[0])) / den if den else 0.0
    m = abs(e[0]) ** (2.0 / 3.0)
    inner = abs(e[1]) + m
    if inner == 0.0:
        return _sign(e[2])
    num = e[2] + 2.0 * (e[1] + math.copysign(m, e[0])) / math.sqrt(inner)
    den = abs(e[2]) + 2.0 * math.sqrt(inner)
    return num / den


LAWS = {LAW_ARBFNN: ArbfnnController, LAW_DROSMC: DrosmcController, LAW_PID: PidController,
        LAW_STA: StaController, LAW_QC: QuasiContinuousController, LAW_ESO_STA: EsoStaController}


def make_controller(n: int, values: Mapping[str, float] | None = None) -> Controller:
    """The controller that the parameter `law` chooses, with every other parameter at its default."""
    law = int((values or {}).get("law", default_values(n)["law"]))
    if law not in LAWS:
        raise ControllerError("law", law, f"must be one of {sorted(LAWS)}")
    return LAWS[law](n, values)
