"""g_hat's three rules (fmu_src/projection.py): the Euclidean projection stays in the set where
g_min <= g_hat <= g_max at every state, is the nearest point of it and never moves away from a point in it
(the step the Lyapunov argument needs), and V does not increase with it active on a plant the network
represents; the clip and the rescale keep their promises; bad values are refused."""
from __future__ import annotations

import numpy as np
import pytest

from hosmc.fmu_src import ControllerError, make_controller
from hosmc.fmu_src.laws import arbfnn
from hosmc.fmu_src.parameters import G_CLIP, G_PROJECT
from hosmc.fmu_src.projection import l1_ball, project_onto, rescale_into
from tests.test_core_laws import closed_loop, lyapunov, settings


def inside(w, room_down, room_up, tol=1e-12):
    return np.maximum(-w, 0).sum() <= -room_down + tol and np.maximum(w, 0).sum() <= room_up + tol


def test_the_l1_ball_projection_is_the_soft_threshold_onto_the_ball():
    rng = np.random.default_rng(1)
    for _ in range(200):
        v, radius = rng.exponential(1.0, rng.integers(1, 30)), rng.uniform(0.0, 5.0)
        p = l1_ball(v, radius)
        assert (p >= 0).all() and p.sum() <= radius + 1e-12
        if v.sum() > radius:  # on the boundary, and v - p is one threshold on every moved entry
            assert p.sum() == pytest.approx(radius, abs=1e-9)
            moved = p > 0
            assert np.allclose((v - p)[moved], (v - p)[moved][0]) if moved.any() else radius == 0


def test_the_projection_lands_in_the_set_is_idempotent_and_never_moves_away_from_it():
    rng = np.random.default_rng(2)
    for _ in range(300):
        size = int(rng.integers(1, 40))
        room_down, room_up = -rng.uniform(0.0, 2.0), rng.uniform(0.0, 2.0)
        w = rng.normal(0.0, 1.0, size)
        p = project_onto(w, room_down, room_up)
        assert inside(p, room_down, room_up)
        assert np.allclose(project_onto(p, room_down, room_up), p, rtol=0, atol=1e-12)  # up to rounding
        star = project_onto(rng.normal(0.0, 1.0, size), room_down, room_up)  # any point of the set
        assert np.linalg.norm(p - star) <= np.linalg.norm(w - star) + 1e-12
        # the nearest point: no other point of the set sampled around p is closer to w
        for _ in range(20):
            other = project_onto(p + rng.normal(0.0, 0.05, size), room_down, room_up)
            assert np.linalg.norm(w - p) <= np.linalg.norm(w - other) + 1e-12


def test_the_rescale_lands_in_the_set_but_is_not_the_nearest_point():
    w, rooms = np.array([3.0, 1.0, -0.5]), (-1.0, 1.0)
    scaled, projected = rescale_into(w, *rooms), project_onto(w, *rooms)
    assert inside(scaled, *rooms) and inside(projected, *rooms)
    assert np.linalg.norm(w - projected) < np.linalg.norm(w - scaled)


@pytest.mark.parametrize("rule", [0, G_PROJECT, G_CLIP])
def test_g_hat_stays_within_its_bounds_under_every_rule(rule):
    n = 2
    c = make_controller(n, settings(n, 2, g_min=0.8, g_max=1.3, gamma_g=0.01, g_projection=rule))
    outs = closed_loop(c, n, 5.0, g=lambda x: 0.2)  # the true gain far below g_min: W_g is pushed down
    assert all(0.8 - 1e-12 <= o.g_hat <= 1.3 + 1e-12 for o in outs)
    grid = [[a, b] for a in np.linspace(-3, 3, 13) for b in np.linspace(-3, 3, 13)]
    g_hats = [c.g_prior + float(c.w_g @ c.rbf.activations(x)) for x in grid]
    if rule == G_CLIP:  # the weights are free: g_hat leaves the bounds away from the visited states
        assert min(g_hats) < 0.8
    else:
        assert min(g_hats) >= 0.8 - 1e-12 and max(g_hats) <= 1.3 + 1e-12


def test_lyapunov_function_does_not_increase_with_the_projection_active(monkeypatch):
    """A plant the network represents exactly, with W_g* just inside tight bounds so that the adaptation's
    steps leave the set and are projected back: V still does not increase (up to the sampling error)."""
    n = 2
    rng = np.random.default_rng(7)
    probe = make_controller(n, settings(n, 2))
    w_f_star = rng.normal(0.0, 0.3, probe.rbf.size)
    w_g_star = rng.uniform(-0.01, 0.01, probe.rbf.size)
    low = 1.0 - 1.05 * np.maximum(-w_g_star, 0).sum()
    high = 1.0 + 1.05 * np.maximum(w_g_star, 0).sum()
    c = make_controller(n, settings(n, 2, g_min=low, g_max=high, g_projection=G_PROJECT, gamma_g=0.05))
    moved = []
    real = arbfnn.project_onto

    def counting(w, down, up):
        out = real(w, down, up)
        moved.append(out is not w)
        return out

    monkeypatch.setattr(arbfnn, "project_onto", counting)
    f = lambda x: float(w_f_star @ c.rbf.activations(x))  # noqa: E731
    g = lambda x: 1.0 + float(w_g_star @ c.rbf.activations(x))  # noqa: E731
    values = []
    original = c.step

    def step(x, yd, h):
        c._last_s = c.surface.evaluate(c.surface.errors(x, yd))[1]
        values.append(lyapunov(c, w_f_star, w_g_star))
        return original(x, yd, h)

    c.step = step
    closed_loop(c, n, 8.0, f=f, g=g, reference=lambda t: [0.2, 0.0, 0.0])
    values = np.array(values)
    assert sum(moved) > 10  # the projection did act
    assert np.max(values - np.minimum.accumulate(values)) < 1e-3 * values[0]


def test_an_unknown_rule_is_refused_by_name():
    with pytest.raises(ControllerError) as err:
        make_controller(2, settings(2, 2, g_projection=3))
    assert err.value.variable == "g_projection"


# --- the continuous (super-twisting) reaching law of the ARBFNN law (reaching_law = 1) ---------------------------
TWISTING = dict(reaching_law=1, k_1=2.0, k_2=3.0, sta_beta=5.0)


@pytest.mark.parametrize("rule", [0, G_PROJECT])
def test_the_twisting_reaching_law_tracks_a_perturbed_plant_with_a_continuous_u(rule):
    import math

    n = 2
    c = make_controller(n, settings(n, 2, g_projection=rule, **TWISTING))
    outs = closed_loop(c, n, 15.0, f=lambda x: 0.3 * math.sin(x[0]) + 0.2, g=lambda x: 1.0 + 0.2 * math.cos(x[0]))
    errors = np.abs([o.e for o in outs])
    assert errors[-1500:].max() < 0.05 * errors[0] and c.v_twist != 0.0
    jumps = np.abs(np.diff([o.u for o in outs[1000:]]))
    assert jumps.max() < 0.5  # no sign switching in u once the transient is over


def test_the_twisting_state_round_trips_and_old_states_still_load():
    n = 2
    a = make_controller(n, settings(n, 2, **TWISTING))
    closed_loop(a, n, 1.0)
    state = a.get_state()
    assert state["v_twist"] == a.v_twist != 0.0
    b = make_controller(n, settings(n, 2, **TWISTING))
    b.set_state(state)
    for k in range(100):
        x, yd = [0.1, 0.05 * k / 100], [0.0, 0.0, 0.0]
        assert a.step(x, yd, 1e-3) == b.step(x, yd, 1e-3)
    old = {k: v for k, v in state.items() if k != "v_twist"}  # saved before the variant existed
    c = make_controller(n, settings(n, 2))
    c.set_state(old)
    assert c.v_twist == 0.0


def test_a_bad_reaching_law_is_refused_by_name():
    with pytest.raises(ControllerError) as err:
        make_controller(2, settings(2, 2, reaching_law=2))
    assert err.value.variable == "reaching_law"
