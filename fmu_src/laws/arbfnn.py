"""ARBFNN-CROSMC, the paper's law (eqs. 21-24, 31), and its variants (fmu_src/README.md, "Neuro-adaptive
variants"): the g_hat rules, the super-twisting reaching term, composite adaptation and the ESO-assisted
uncertainty estimate. Every variant is off by default."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ..parameters import ESTIMATOR_ESO, G_CLIP, G_PROJECT, LEAKAGE_E, REACHING_TWISTING
from ..projection import project_onto, rescale_into
from ..rbf import RbfLayer
from .base import Command, Controller, ControllerError, root, sign
from .registry import LAW_ARBFNN


class ArbfnnStates(NamedTuple):
    weights: np.ndarray  # rows W_f and W_g
    varsigma_hat: float
    v_twist: float  # the super-twisting integral of the continuous reaching law (0 with the paper's)
    composite: tuple = ()  # (z_f, p_f): the filtered measurement and prediction of composite adaptation
    observer: tuple = ()  # the ESO's states z_1..z_n, d_hat (uncertainty_estimator = 1)


class ArbfnnSample(NamedTuple):
    """What one sample's adaptation needs from its control computation."""

    psi: np.ndarray
    f_hat: float
    g_hat: float
    y: float  # the measured y (the ESO's input)
    top: float  # the measured y^(n-1) (composite adaptation's measurement)


class ArbfnnController(Controller):
    """ARBFNN-CROSMC: u = [N - f_hat - k_{r-1} s^(r-2) - k_r s^(r-1) - R - varsigma_hat] / g_hat.

    f_hat = W_f' Psi(x), g_hat = g_0 + W_g' Psi(x) with g_0 the nominal g_n(0); W_g is kept so that
    g_min <= g_hat <= g_max for every x (rescaled, or projected: `g_projection`, projection.py), or g_hat is
    clipped at the current state only. Adaptation (docs/control-laws.md, from V of eq. 32 with e = y - y_d):
    dW_f/dt = drive Psi / gamma_f, dW_g/dt = drive Psi u / gamma_g, d varsigma_hat/dt = drive / gamma_delta.
    With reaching_law = 1 (not in the paper) the reaching term k_r drive becomes super-twisting on the drive:
    k_r |drive|^(1/2) sign(drive) + v, v' = sta_beta sign(drive) (continuous u; v held while saturated).
    composite_gain kappa > 0 adds the prediction error eps = (y^(n), filtered) - (f_hat + g_hat u + varsigma_hat,
    filtered) to the adaptation, normalized by m^2 = 1 + |Psi|^2 (1 + u^2): dW_f/dt += kappa eps Psi / m^2,
    dW_g/dt += kappa eps Psi u / m^2, d varsigma_hat/dt += kappa eps / m^2. uncertainty_estimator = 1 replaces
    varsigma_hat by an ESO's estimate of what the network leaves.
    """

    law = LAW_ARBFNN

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.g_prior = self.model.g0_prior
        self.inv_gamma = (1.0 / v["gamma_f"], 1.0 / v["gamma_g"], 1.0 / v["gamma_delta"])
        self.leakage, self.leakage_gain = int(v["leakage"]), v["leakage_gain"]
        self.g_rule = int(v["g_projection"])
        self.twisting, self.sta_beta = int(v["reaching_law"]) == REACHING_TWISTING, v["sta_beta"]
        self.kappa, self.tau = v["composite_gain"], v["composite_filter_s"]
        self.eso = int(v["uncertainty_estimator"]) == ESTIMATOR_ESO
        if self.eso:  # the gains of the observer only when it is used (eso_bandwidth is checked for it only)
            w = v["eso_bandwidth"]
            self.eso_gains = [math.comb(self.n + 1, i) * w ** i for i in range(1, self.n + 2)]
        if not hasattr(self, "rbf"):  # the layout is structural: fixed after the first setup
            inputs = int(v["rbf_inputs"])
            self.rbf = RbfLayer([v[f"rbf_lo[{i}]"] for i in range(1, inputs + 1)],
                                [v[f"rbf_hi[{i}]"] for i in range(1, inputs + 1)], int(v["rbf_per_dim"]),
                                v["rbf_width"])
            self.weights = np.zeros((2, self.rbf.size))  # rows W_f and W_g: one product gives f_hat, g_hat
            self.varsigma_hat = 0.0
            self.v_twist = 0.0
            self.composite, self.observer = (), ()  # started at the first sample that needs them
            self._rates = np.zeros((2, 1))

    @property
    def w_f(self) -> np.ndarray:
        return self.weights[0]

    @property
    def w_g(self) -> np.ndarray:
        return self.weights[1]

    def _control(self, x, yd, e, s) -> Command:
        psi = self.rbf.activations(x)
        f_hat, g_part = (self.weights @ psi).tolist()
        g_hat = self.g_prior + g_part
        if self.g_rule == G_CLIP:
            g_hat = min(self.g_max, max(self.g_min, g_hat))
        n_term = self.surface.shared_term(e, s, yd[self.n])
        if self.twisting:
            drive, reaching = self._reaching(s, root)
            reaching += self.v_twist
        else:
            drive, reaching = self._reaching(s, float)
        if self.eso and not self.observer:  # the observer starts on the first measurement, d_hat = 0
            self.observer = (*x[: self.n], 0.0)
        estimate = self.observer[self.n] if self.eso else self.varsigma_hat
        u_raw = (n_term - f_hat - reaching - estimate) / g_hat
        if not (self.kappa or self.eso):
            return Command(u_raw, drive, f_hat, g_hat, psi)
        return Command(u_raw, drive, f_hat, g_hat, ArbfnnSample(psi, f_hat, g_hat, x[0], x[self.n - 1]))

    def _adapted(self, h, drive, u, pending, hold) -> ArbfnnStates:
        sample = pending if isinstance(pending, ArbfnnSample) else None
        psi = sample.psi if sample is not None else pending
        observer = self._observed(h, u, sample) if self.eso else ()
        if hold:
            return ArbfnnStates(self.weights, self.varsigma_hat, self.v_twist, self.composite, observer)
        a_f, a_g, a_d = self.inv_gamma
        rates = self._rates
        rates[0, 0], rates[1, 0] = h * drive * a_f, h * drive * u * a_g
        weights = self.weights + rates * psi
        vh = self.varsigma_hat + h * drive * a_d
        composite = self.composite
        if self.kappa:
            weights, vh, composite = self._composite(h, u, sample, weights, vh)
        if self.leakage:  # dW/dt = (adaptation law) - rate W; rate = gain (sigma-mod.) or gain |drive| (e-mod.)
            rate = h * self.leakage_gain * (abs(drive) if self.leakage == LEAKAGE_E else 1.0)
            weights -= rate * self.weights
            vh -= rate * self.varsigma_hat
        if self.g_rule != G_CLIP:
            row = weights[1]
            keep = project_onto if self.g_rule == G_PROJECT else rescale_into
            projected = keep(row, self.g_min - self.g_prior, self.g_max - self.g_prior)
            if projected is not row:  # moved into the set: copy it in (untouched, it is already there)
                weights[1] = projected
        v_twist = self.v_twist + h * self.sta_beta * sign(drive) if self.twisting else self.v_twist
        return ArbfnnStates(weights, vh, v_twist, composite, observer)

    def _composite(self, h: float, u: float, sample: ArbfnnSample, weights: np.ndarray, vh: float):
        """The prediction-error terms of composite adaptation. y^(n) is not measured: both sides pass the same
        first-order filter (time constant composite_filter_s), which makes the measured side a derivative
        of the measured y^(n-1) without differentiating noise at the sample rate."""
        prediction = sample.f_hat + sample.g_hat * u + self.varsigma_hat
        z_f, p_f = self.composite or (sample.top, prediction)
        eps = (sample.top - z_f) / self.tau - p_f
        # the normalized gradient (Ioannou and Sun, 4.3): the step stays bounded however large u and Psi are
        step = h * self.kappa * eps / (1.0 + float(sample.psi @ sample.psi) * (1.0 + u * u))
        weights = weights + step * np.array([[1.0], [u]]) * sample.psi
        vh = vh + step
        alpha = -math.expm1(-h / self.tau)  # the filters, exact for a held input: stable at any step
        return weights, vh, (z_f + alpha * (sample.top - z_f), p_f + alpha * (prediction - p_f))

    def _observed(self, h: float, u: float, sample: ArbfnnSample) -> tuple:
        """The ESO after the step: z_1..z_n track y..y^(n-1), d_hat what f_hat + g_hat u leaves of y^(n)."""
        z, n, gains = self.observer, self.n, self.eso_gains
        innovation = sample.y - z[0]
        new = [z[i] + h * (z[i + 1] + gains[i] * innovation) for i in range(n)]
        new[n - 1] += h * (sample.f_hat + sample.g_hat * u)
        new.append(z[n] + h * gains[n] * innovation)
        return tuple(new)

    def _adapted_check(self, adapted: ArbfnnStates) -> float:
        total = float(adapted.weights.sum()) + adapted.varsigma_hat + adapted.v_twist
        return total + sum(adapted.composite) + sum(adapted.observer) if self.kappa or self.eso else total

    def _commit(self, adapted: ArbfnnStates) -> None:
        self.weights, self.varsigma_hat, self.v_twist, self.composite, self.observer = adapted

    def _estimate(self) -> float:
        return self.observer[self.n] if self.eso and self.observer else self.varsigma_hat

    def get_state(self) -> dict:
        state = super().get_state()
        state.update(W_f=self.w_f.tolist(), W_g=self.w_g.tolist(), varsigma_hat=self.varsigma_hat,
                     v_twist=self.v_twist, composite=list(self.composite), observer=list(self.observer))
        return state

    def set_state(self, state: Mapping) -> None:
        weights = np.array([state["W_f"], state["W_g"]], dtype=float)
        if weights.shape != (2, self.rbf.size):
            raise ControllerError("state.W_f", weights.shape, f"expected 2 x {self.rbf.size} weights")
        super().set_state(state)
        self.weights, self.varsigma_hat = weights, float(state["varsigma_hat"])
        # a state saved before a variant existed has none of its states: they start afresh
        self.v_twist = float(state.get("v_twist", 0.0))
        composite = [float(v) for v in state.get("composite", [])]
        observer = [float(v) for v in state.get("observer", [])]
        if len(composite) not in (0, 2) or len(observer) not in (0, self.n + 1):
            raise ControllerError("state.observer", len(observer), f"expected 0 or {self.n + 1} observer states "
                                  "and 0 or 2 composite filter states")
        self.composite, self.observer = tuple(composite), tuple(observer)
