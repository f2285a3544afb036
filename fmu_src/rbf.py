"""Gaussian radial-basis-function layer (eq. 20) with centres on a grid over a stated range."""
from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def width_from_ranges(lo: Sequence[float], hi: Sequence[float]) -> float:
    """The width that makes every Gaussian cover the operating range: the largest range of an input (1 when
    every range is a point). For the pendulum's [-1, 1]^2 it is 2, the default width."""
    return max([b - a for a, b in zip(lo, hi)] + [0.0]) or 1.0


class RbfLayer:
    """psi_l(x) = exp(-||x - c_l||^2 / sigma^2) over the first `inputs` state components.

    The paper gives no layout; broad Gaussians (width at least the operating range) work for the pendulum,
    hence a plain grid with one shared width. The width does matter through how g_hat is kept in bounds
    (fmu_src/README.md, "How g_hat is kept in bounds").
    """

    def __init__(self, lo: Sequence[float], hi: Sequence[float], per_dim: int, width: float):
        """Centres on a grid of per_dim points per input over [lo, hi]; width 0: width_from_ranges."""
        width = width or width_from_ranges(lo, hi)
        axes = [np.linspace(a, b, per_dim) if per_dim > 1 else np.array([0.5 * (a + b)]) for a, b in zip(lo, hi)]
        self.centres = np.array(list(itertools.product(*axes)), dtype=float)  # shape (m, inputs)
        self.inputs = len(axes)
        self.size = len(self.centres)
        inv_width2 = 1.0 / (width * width)
        # -||x - c||^2 / sigma^2 = [2 c / sigma^2, -||c||^2 / sigma^2] . [x, 1] - ||x||^2 / sigma^2:
        # one small matrix-vector product and an exp per evaluation
        self._affine = np.hstack([2.0 * inv_width2 * self.centres,
                                  -inv_width2 * np.einsum("ij,ij->i", self.centres, self.centres)[:, None]])
        self._inv_width2 = inv_width2

    def activations(self, x: Sequence[float]) -> np.ndarray:
        """Psi(x) for the leading `inputs` components of x (the rest is ignored); every psi_l in (0, 1]."""
        head = list(x[: self.inputs])
        z = self._affine @ np.array(head + [1.0])
        z -= sum([v * v for v in head]) * self._inv_width2
        np.minimum(z, 0.0, out=z)  # rounding must not push a psi above 1 (the projection relies on it)
        return np.exp(z, out=z)
