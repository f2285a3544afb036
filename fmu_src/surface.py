"""The r-th order sliding surface of eq. 4, implemented as the filter it is.

    sigma = e^(n-1) + sum_{i<n-1} lambda_i e^(i) + lambda_I * integral(e)
    s^(r-1) + sum_{j<r-1} alpha_j s^(j) = sigma

The controller carries z_j = s^(j) for j = 0..r-2 and the error integral as states; s^(r-1) follows
algebraically. For r = 1 there is no filter and s = sigma.
"""
from __future__ import annotations

from collections.abc import Sequence


class SlidingSurface:
    """Tracking errors, the surface variables s, s', ..., s^(r-1) and the shared term N of the laws."""

    def __init__(self, n: int, r: int, lambdas: Sequence[float], lambda_i: float, alphas: Sequence[float]):
        self.n, self.r = n, r
        self.retune(lambdas, lambda_i, alphas)
        self.integral = 0.0
        self.z = [0.0] * (r - 1)

    def retune(self, lambdas: Sequence[float], lambda_i: float, alphas: Sequence[float]) -> None:
        self.lambdas = list(lambdas[: self.n - 1])
        self.lambda_i = float(lambda_i)
        self.alphas = list(alphas[: self.r - 1])

    def errors(self, x: Sequence[float], yd: Sequence[float]) -> list[float]:
        """e^(i) = x[i] - yd[i] for i = 0..n-1 (e = y - y_d)."""
        return [x[i] - yd[i] for i in range(self.n)]

    def evaluate(self, e: Sequence[float]) -> tuple[float, list[float]]:
        """sigma and [s, s', ..., s^(r-1)] at the current filter state."""
        sigma = e[self.n - 1] + self.lambda_i * self.integral
        for i, lam in enumerate(self.lambdas):
            sigma += lam * e[i]
        top = sigma
        for j, a in enumerate(self.alphas):
            top -= a * self.z[j]
        return sigma, self.z + [top]

    def shared_term(self, e: Sequence[float], s: Sequence[float], yd_n: float) -> float:
        """N = sum_{j=1}^{r-1} alpha_{j-1} s^(j) + y_d^(n) - sum_{i=1}^{n-1} lambda_{i-1} e^(i) - lambda_I e.

        Then s^(r) = f + g u + delta - N, so every law is u = (N - f_est - [reaching terms]) / g_est.
        """
        total = yd_n - self.lambda_i * e[0]
        for j in range(1, self.r):
            total += self.alphas[j - 1] * s[j]
        for i in range(1, self.n):
            total -= self.lambdas[i - 1] * e[i]
        return total

    def advanced(self, h: float, e0: float, s: Sequence[float], hold_integral: bool) -> tuple[float, list[float]]:
        """The states after a step of h: forward Euler on z_j' = s^(j+1) and I' = e, inputs held.

        Returned rather than stored, so that a step whose result is not finite leaves the state untouched.
        """
        integral = self.integral if hold_integral else self.integral + h * e0
        return integral, [self.z[j] + h * s[j + 1] for j in range(self.r - 1)]

    def commit(self, integral: float, z: list[float]) -> None:
        self.integral, self.z = integral, z
