"""ARBFNN-CROSMC, the paper's law (eqs. 21-24, 31), and its variants (fmu_src/README.md, "Neuro-adaptive
variants"): the g_hat rules, the super-twisting reaching term, composite adaptation and the ESO-assisted
uncertainty estimate. Every variant is off by default."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ...fmu_common.parameters import ParameterProblem, power_problems
from ...fmu_common.parameters import ParamSpec as P
from ..parameters import (
    ESTIMATOR_ESO,
    ESTIMATOR_INTEGRAL,
    G_CLIP,
    G_PROJECT,
    G_RESCALE,
    LEAKAGE_E,
    LEAKAGE_NONE,
    PRIOR_NOMINAL,
    PRIOR_NONE,
    REACHING_LINEAR,
    REACHING_TWISTING,
)
from ..projection import project_onto, rescale_into
from ..rbf import RbfLayer
from .base import (
    ESO_BANDWIDTH_SPACE,
    SURFACE_SPACE,
    Command,
    Controller,
    ControllerError,
    reaching_space,
    root,
    sign,
    twisting_space,
)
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

    f_hat = W_f' Psi(x) (+ f_n(x) with f_prior = 1), g_hat = g_0 + W_g' Psi(x) with g_0 the nominal g_n(0);
    W_g is kept so that g_min <= g_hat <= g_max for every activation vector, so at every x (rescaled, or
    projected onto that set, which is stricter than needed: `g_projection`, projection.py), or g_hat is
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
    # the named variants of `hosmc compare`: on each table's paper gains, and as matched contenders on T1 (their
    # settings over the paper's law, and the parameters the matched comparison tunes: None = search_space)
    table_variants = {
        "ARBFNN-zeta": {"surface_variant": 1, "zeta_pole": 5.0},  # relative degree one
        "ARBFNN-fast-delta": {"gamma_delta": 0.05},  # 20x faster lumped-uncertainty estimate
        "ARBFNN-leakage": {"leakage": 1, "leakage_gain": 0.01},  # sigma-modification
        "ARBFNN-tight-g": {"g_min": 0.6, "g_max": 2.5},  # better-conditioned g_hat
    }
    matched_variants = {
        "ARBFNN-projection": ({"g_projection": 1}, None),
        "ARBFNN-zeta": ({"g_projection": 1, "surface_variant": 1, "zeta_pole": 5.0},
                        ["surface_pole", "k_2", "zeta_pole", "gamma_f", "gamma_delta"]),
        "ARBFNN-twisting": ({"g_projection": 1, "reaching_law": 1, "k_2": 5.0, "sta_beta": 20.0}, None),
        "ARBFNN-composite": ({"g_projection": 1, "composite_gain": 10.0}, None),
        "ARBFNN-ESO": ({"g_projection": 1, "uncertainty_estimator": 1, "eso_bandwidth": 20.0}, None),
        # the nominal model as f_hat's prior (issue #28: what made ESO-STA as strong as a textbook one)
        "ARBFNN-nominal": ({"g_projection": 1, "f_prior": 1}, None),
        "ARBFNN-composite-nominal": ({"g_projection": 1, "composite_gain": 10.0, "f_prior": 1}, None),
        "ARBFNN-ESO-nominal": ({"g_projection": 1, "uncertainty_estimator": 1, "eso_bandwidth": 20.0, "f_prior": 1},
                               None),
    }

    @classmethod
    def own_parameters(cls, n: int) -> list[P]:
        specs = [
            P("gamma_f", 0.8, "Adaptation gain gamma_f: dW_f/dt = s^(r-1) Psi / gamma_f", min=0.0,
              min_exclusive=True),
            P("gamma_g", 0.75, "Adaptation gain gamma_g: dW_g/dt = s^(r-1) Psi u / gamma_g (projected)", min=0.0,
              min_exclusive=True),
            P("gamma_delta", 1.0, "Adaptation gain gamma_delta: d varsigma_hat/dt = s^(r-1) / gamma_delta", min=0.0,
              min_exclusive=True),
            P("leakage", LEAKAGE_NONE, "Leakage of the estimator states: 0 = none (paper), 1 = sigma-modification, "
              "2 = e-modification", kind="integer", min=0, max=2, tunable=False),
            P("g_projection", G_RESCALE, "How g_hat is kept in [g_min, g_max]: 0 = W_g rescaled into the set C "
              "where it holds for every activation vector, so at every x (default, the tables'), 1 = Euclidean "
              "projection of W_g onto C (the parameter projection of adaptive control; C is smaller than the "
              "set that keeps the bounds at every x: projection.py), 2 = g_hat clipped at the current state only",
              kind="integer", min=0, max=2, tunable=False),
            P("reaching_law", REACHING_LINEAR, "Reaching term of the ARBFNN law: 0 = k_r drive (paper), 1 = "
              "super-twisting on the drive, k_r |drive|^(1/2) sign(drive) + v, v' = sta_beta sign(drive) (not in "
              "the paper)", kind="integer", min=0, max=1, tunable=False),
            P("composite_gain", 0.0, "Composite adaptation gain kappa of the ARBFNN law: the weights and "
              "varsigma_hat also follow the prediction error of y^(n) (0 = off, the paper's law)", min=0.0),
            P("composite_filter_s", 0.02, "Time constant of composite adaptation's filters", unit="s", min=0.0,
              min_exclusive=True),
            P("uncertainty_estimator", ESTIMATOR_INTEGRAL, "Lumped-uncertainty estimate of the ARBFNN law: 0 = "
              "varsigma_hat, d/dt = drive / gamma_delta (paper), 1 = an ESO (bandwidth eso_bandwidth) estimating "
              "what the network leaves of y^(n)", kind="integer", min=0, max=1, tunable=False),
            P("f_prior", PRIOR_NONE, "Prior of the ARBFNN law's f_hat: 0 = none, the network learns all of f from "
              "zero weights (paper), 1 = the nominal model's f_n(x), the network learns what it misses (not in the "
              "paper; with nominal_model = 0, f_n = 0 and both are the same)", kind="integer", min=0, max=1,
              tunable=False),
            P("leakage_gain", 0.01, "Leakage gain (1/s for sigma-modification)", min=0.0),
            P("rbf_inputs", min(n, 2), f"Number of leading state components [y, y', ...] fed to the RBF network "
              f"(1..{n})", kind="integer", min=1, max=n, tunable=False),
            P("rbf_per_dim", 5, "RBF centres per input dimension (grid); neurons m = rbf_per_dim^rbf_inputs",
              kind="integer", min=1, max=50, tunable=False),
            P("rbf_width", 2.0, "Gaussian width sigma_l of every neuron: psi = exp(-||x - c||^2 / sigma^2); 0 = "
              "from the operating ranges: the largest rbf_hi[i] - rbf_lo[i]", min=0.0, tunable=False),
        ]
        for i in range(1, n + 1):
            specs.append(P(f"rbf_lo[{i}]", -1.0, f"Lowest RBF centre along state component x[{i}]", tunable=False))
            specs.append(P(f"rbf_hi[{i}]", 1.0, f"Highest RBF centre along state component x[{i}]", tunable=False))
        return specs

    @classmethod
    def problems(cls, get, n: int) -> list[ParameterProblem]:
        problems = [ParameterProblem(f"rbf_lo[{i}]", get(f"rbf_lo[{i}]"), f"must not exceed rbf_hi[{i}] = "
                                     f"{get(f'rbf_hi[{i}]')!r}")
                    for i in range(1, n + 1) if get(f"rbf_lo[{i}]") > get(f"rbf_hi[{i}]")]
        if get("uncertainty_estimator") == ESTIMATOR_ESO:
            problems += power_problems(get, [("eso_bandwidth", n + 1)])
        return problems

    @classmethod
    def search_space(cls, r: int, values: Mapping[str, float]) -> dict[str, tuple[float, float]]:
        """The surface pole, the reaching gains and the adaptation rates, and the knobs of the variants that
        `values` switch on."""
        space = {**SURFACE_SPACE, **reaching_space(r), "gamma_f": (0.01, 10.0), "gamma_delta": (0.005, 10.0)}
        if values.get("reaching_law", 0) == REACHING_TWISTING:
            space.update(twisting_space(r))
        if values.get("composite_gain", 0.0) > 0:
            space["composite_gain"] = (0.01, 1000.0)
        if values.get("uncertainty_estimator", 0) == ESTIMATOR_ESO:  # the ESO replaces varsigma_hat: its bandwidth
            del space["gamma_delta"]
            space["eso_bandwidth"] = ESO_BANDWIDTH_SPACE
        return space

    def _setup(self, v: Mapping[str, float]) -> None:
        super()._setup(v)
        self.g_prior = self.model.g0_prior
        self.inv_gamma = (1.0 / v["gamma_f"], 1.0 / v["gamma_g"], 1.0 / v["gamma_delta"])
        self.leakage, self.leakage_gain = int(v["leakage"]), v["leakage_gain"]
        self.g_rule = int(v["g_projection"])
        self.twisting, self.sta_beta = int(v["reaching_law"]) == REACHING_TWISTING, v["sta_beta"]
        self.kappa, self.tau = v["composite_gain"], v["composite_filter_s"]
        self.eso = int(v["uncertainty_estimator"]) == ESTIMATOR_ESO
        self.f_prior = int(v["f_prior"]) == PRIOR_NOMINAL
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
        if self.f_prior:  # the network learns what the nominal model misses
            f_hat += self.model.f(x)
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
