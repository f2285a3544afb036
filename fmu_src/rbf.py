"""Gaussian radial-basis-function layer (eq. 20) with centres on a grid over a stated range."""
from __future__ import annotations

import itertools
from typing import Sequence

import numpy as np


class RbfLayer:
    """psi_l(x) = exp(-||x - c_l||^2 / sigma^2) over the first `inputs` state components.

    The paper gives no layout; broad Gaussians (width at least the operating range) worked for the pendulum
    and the layout barely mattered (control-laws.md item 6), hence a plain grid with one shared width.
    """

    def __init__(self, lo: Sequence[float], hi: Sequence[float], per_dim: int, width: float):
        axes = [np.linspace(a, b, per_dim) if per_dim > 1 else np.array([0.5 * (a + b)]) for a, b in zip(lo, hi)]
        self.centres = np.array(list(itertools.product(*axes)), dtype=float)  # shape (m, inputs)
        self.inputs = len(axes)
        self.size = len(self.centres)
        self._inv_width2 = 1.0 / (width * width)
        # ||x - c||^2 = ||x||^2 - 2 c.x + ||c||^2: one small matrix-vector product per evaluation
        self._c2 = np.einsum("ij,ij->i", self.centres, self.centres)
        self._minus2c = -2.0 * self.centres

    def activations(self, x: Sequence[float]) -> np.ndarray:
        """Psi(x) for the leading `inputs` components of x (the rest is ignored)."""
        xv = np.asarray(x[: self.inputs], dtype=float)
        d2 = self._c2 + self._minus2c @ xv + float(xv @ xv)
        return np.exp(-np.maximum(d2, 0.0) * self._inv_width2)
