"""Keeping g_hat = g_0 + W_g' Psi(x) within [g_min, g_max] for every x: the three rules of `g_projection`.

Every activation lies in (0, 1], so W_g' Psi lies between -||W_g^-||_1 and ||W_g^+||_1 (the sums of the
negative and of the positive weights) for every activation vector Psi in (0, 1]^m. The set

    C = { W : ||W^-||_1 <= g_0 - g_min  and  ||W^+||_1 <= g_max - g_0 }

is exactly the set of weights for which g_min <= g_hat <= g_max holds for *every such vector*. That implies
the bounds at every state, but it is stricter than "at every state": the activations a state can produce are
a small part of (0, 1]^m (Gaussian bumps far apart are never all near 1 at once), so a weight vector outside
C may still keep g_hat in bounds over the whole operating range (one found by the matched comparison keeps
g_hat within [0.79, 1.56] everywhere and is moved all the same). C is a sufficient condition, and what the
stability argument assumes is correspondingly strong: the ideal weights W* lie in C (not merely keep g in
bounds on the states the plant visits). The exact set, {W : g_min <= g_0 + W' Psi(x) <= g_max for x in a
region}, is an intersection of half-spaces, one pair per x: its projection is a quadratic program, not done
here.

- `rescale_into` (g_projection = 0, the default, as in every table so far): scale the negative weights, or
  the positive ones, back onto the boundary. It lands in C, but it is not the Euclidean projection: it does
  not preserve ||W - W*|| <= ||W_unprojected - W*|| for a W* in C, the step the Lyapunov argument needs.
- `project_onto` (g_projection = 1): the Euclidean projection onto C, the parameter projection of the
  adaptive-control literature in discrete time (Ioannou and Sun, "Robust Adaptive Control", sec. 4.5 and
  8.5). C is a product of two l1-balls over the sign-sets (a projection never flips a sign), so it is the
  l1-ball projection (Duchi et al., ICML 2008) of the negative magnitudes and of the positive ones.
- g_projection = 2 leaves the weights free and clips g_hat at the current state only (closest to eq. 38,
  which has no guard); that lives in the law itself.
"""
from __future__ import annotations

import numpy as np


def rescale_into(w: np.ndarray, room_down: float, room_up: float) -> np.ndarray:
    """w scaled part by part into C (room_down = g_min - g_0 <= 0, room_up = g_max - g_0 >= 0); w itself when
    it is inside already."""
    total, size = float(w.sum()), float(np.abs(w).sum())
    pos, neg = 0.5 * (size + total), 0.5 * (total - size)  # the sums of the positive and negative parts
    if pos > room_up or neg < room_down:
        w = w.copy()
        if pos > room_up:
            w[w > 0.0] *= room_up / pos
        if neg < room_down:
            w[w < 0.0] *= room_down / neg
    return w


def l1_ball(v: np.ndarray, radius: float) -> np.ndarray:
    """The Euclidean projection of a non-negative vector onto {u >= 0 : sum u <= radius}."""
    if v.sum() <= radius:
        return v
    if radius <= 0.0:
        return np.zeros_like(v)
    u = np.sort(v)[::-1]
    cumulative = np.cumsum(u)
    ranks = np.arange(1, len(u) + 1)
    rho = int(np.nonzero(u - (cumulative - radius) / ranks > 0.0)[0][-1])
    theta = (cumulative[rho] - radius) / (rho + 1)
    return np.maximum(v - theta, 0.0)


def project_onto(w: np.ndarray, room_down: float, room_up: float) -> np.ndarray:
    """The Euclidean projection of w onto C; w itself when it is inside already."""
    positive, negative = np.maximum(w, 0.0), np.maximum(-w, 0.0)
    if positive.sum() <= room_up and negative.sum() <= -room_down:
        return w
    return l1_ball(positive, room_up) - l1_ball(negative, -room_down)
