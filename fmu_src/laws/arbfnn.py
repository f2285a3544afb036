"""ARBFNN-CROSMC, the paper's law (eqs. 21-24, 31)."""
from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np

from ..parameters import G_CLIP, G_PROJECT, LEAKAGE_E, REACHING_TWISTING
from ..projection import project_onto, rescale_into
from ..rbf import RbfLayer
from .base import Command, Controller, ControllerError, root, sign
from .registry import LAW_ARBFNN


class ArbfnnStates(NamedTuple):
    weights: np.ndarray  # rows W_f and W_g
    varsigma_hat: float
    v_twist: float  # the super-twisting integral of the continuous reaching law (0 with the paper's)


class ArbfnnController(Controller):
    """ARBFNN-CROSMC: u = [N - f_hat - k_{r-1} s^(r-2) - k_r s^(r-1) - R - varsigma_hat] / g_hat.

    f_hat = W_f' Psi(x), g_hat = g_0 + W_g' Psi(x) with g_0 the nominal g_n(0); W_g is kept so that
    g_min <= g_hat <= g_max for every x (rescaled, or projected: `g_projection`, projection.py), or g_hat is
    clipped at the current state only. Adaptation (docs/control-laws.md, from V of eq. 32 with e = y - y_d):
    dW_f/dt = drive Psi / gamma_f, dW_g/dt = drive Psi u / gamma_g, d varsigma_hat/dt = drive / gamma_delta.
    With reaching_law = 1 (not in the paper) the reaching term k_r drive becomes super-twisting on the drive:
    k_r |drive|^(1/2) sign(drive) + v, v' = sta_beta sign(drive) (continuous u; v held while saturated).
    """

    law = LAW_ARBFNN

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.g_prior = self.model.g0_prior
        self.inv_gamma = (1.0 / v["gamma_f"], 1.0 / v["gamma_g"], 1.0 / v["gamma_delta"])
        self.leakage, self.leakage_gain = int(v["leakage"]), v["leakage_gain"]
        self.g_rule = int(v["g_projection"])
        self.twisting, self.sta_beta = int(v["reaching_law"]) == REACHING_TWISTING, v["sta_beta"]
        if not hasattr(self, "rbf"):  # the layout is structural: fixed after the first setup
            inputs = int(v["rbf_inputs"])
            self.rbf = RbfLayer([v[f"rbf_lo[{i}]"] for i in range(1, inputs + 1)],
                                [v[f"rbf_hi[{i}]"] for i in range(1, inputs + 1)], int(v["rbf_per_dim"]),
                                v["rbf_width"])
            self.weights = np.zeros((2, self.rbf.size))  # rows W_f and W_g: one product gives f_hat, g_hat
            self.varsigma_hat = 0.0
            self.v_twist = 0.0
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
        u_raw = (n_term - f_hat - reaching - self.varsigma_hat) / g_hat
        return Command(u_raw, drive, f_hat, g_hat, psi)

    def _adapted(self, h, drive, u, psi, hold) -> ArbfnnStates:
        if hold:
            return ArbfnnStates(self.weights, self.varsigma_hat, self.v_twist)
        a_f, a_g, a_d = self.inv_gamma
        rates = self._rates
        rates[0, 0], rates[1, 0] = h * drive * a_f, h * drive * u * a_g
        weights = self.weights + rates * psi
        vh = self.varsigma_hat + h * drive * a_d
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
        return ArbfnnStates(weights, vh, v_twist)

    def _adapted_check(self, adapted: ArbfnnStates) -> float:
        return float(adapted.weights.sum()) + adapted.varsigma_hat + adapted.v_twist

    def _commit(self, adapted: ArbfnnStates) -> None:
        self.weights, self.varsigma_hat, self.v_twist = adapted

    def _estimate(self) -> float:
        return self.varsigma_hat

    def get_state(self) -> dict:
        state = super().get_state()
        state.update(W_f=self.w_f.tolist(), W_g=self.w_g.tolist(), varsigma_hat=self.varsigma_hat,
                     v_twist=self.v_twist)
        return state

    def set_state(self, state: Mapping) -> None:
        weights = np.array([state["W_f"], state["W_g"]], dtype=float)
        if weights.shape != (2, self.rbf.size):
            raise ControllerError("state.W_f", weights.shape, f"expected 2 x {self.rbf.size} weights")
        super().set_state(state)
        self.weights, self.varsigma_hat = weights, float(state["varsigma_hat"])
        self.v_twist = float(state.get("v_twist", 0.0))  # a state saved before reaching_law existed has none
