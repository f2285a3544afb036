"""ARBFNN-CROSMC, the paper's law (eqs. 21-24, 31)."""
from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from ..parameters import LEAKAGE_E
from ..rbf import RbfLayer
from .base import Command, Controller, ControllerError
from .registry import LAW_ARBFNN


class ArbfnnStates(NamedTuple):
    weights: np.ndarray  # rows W_f and W_g
    varsigma_hat: float


class ArbfnnController(Controller):
    """ARBFNN-CROSMC: u = [N - f_hat - k_{r-1} s^(r-2) - k_r s^(r-1) - R - varsigma_hat] / g_hat.

    f_hat = W_f' Psi(x), g_hat = g_0 + W_g' Psi(x) with g_0 the nominal g_n(0); W_g is rescaled so that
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

    def _control(self, x, yd, e, s) -> Command:
        psi = self.rbf.activations(x)
        f_hat, g_part = (self.weights @ psi).tolist()
        g_hat = self.g_prior + g_part
        n_term = self.surface.shared_term(e, s, yd[self.n])
        drive, reaching = self._reaching(s, float)
        u_raw = (n_term - f_hat - reaching - self.varsigma_hat) / g_hat
        return Command(u_raw, drive, f_hat, g_hat, psi)

    def _adapted(self, h, drive, u, psi, hold) -> ArbfnnStates:
        if hold:
            return ArbfnnStates(self.weights, self.varsigma_hat)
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
        return ArbfnnStates(weights, vh)

    def _project(self, w_g: np.ndarray) -> np.ndarray:
        """Keep g_min <= g_0 + W_g' Psi <= g_max for every x.

        Since 0 < psi_l <= 1, W_g' Psi lies between the sum of the negative and the sum of the positive
        weights; scaling each part back to its bound keeps the whole set inside, for every x.
        """
        room_up, room_down = self.g_max - self.g_prior, self.g_min - self.g_prior
        total, size = float(w_g.sum()), float(np.abs(w_g).sum())
        pos, neg = 0.5 * (size + total), 0.5 * (total - size)  # the sums of the positive and negative parts
        if pos > room_up or neg < room_down:
            w_g = w_g.copy()
            if pos > room_up:
                w_g[w_g > 0.0] *= room_up / pos
            if neg < room_down:
                w_g[w_g < 0.0] *= room_down / neg
        return w_g

    def _adapted_check(self, adapted: ArbfnnStates) -> float:
        return float(adapted.weights.sum()) + adapted.varsigma_hat

    def _commit(self, adapted: ArbfnnStates) -> None:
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
