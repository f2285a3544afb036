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


# --- composite adaptation and the ESO-assisted estimate of the ARBFNN law ----------------------------------------
def perturbed(x):
    import math

    return 0.3 * math.sin(x[0]) + 0.2


@pytest.mark.parametrize("extra", [dict(composite_gain=10.0), dict(composite_gain=10.0, g_projection=G_PROJECT),
                                   dict(uncertainty_estimator=1, eso_bandwidth=20.0)])
def test_the_variants_track_a_perturbed_plant(extra):
    n = 2
    c = make_controller(n, settings(n, 2, **extra))
    outs = closed_loop(c, n, 15.0, f=perturbed, g=lambda x: 1.0 + 0.2 * np.cos(x[0]))
    errors = np.abs([o.e for o in outs])
    assert errors[-1500:].max() < 0.05 * errors[0] and all(np.isfinite([o.u for o in outs]))
    assert (len(c.composite) == 2) == ("composite_gain" in extra)
    assert (len(c.observer) == n + 1) == ("eso_bandwidth" in extra)


def test_composite_adaptation_learns_the_plant_better():
    """On a plant the network represents, the prediction error drives the weights: after the same run the
    network predicts the plant's f better with composite adaptation than without."""
    n = 2
    rng = np.random.default_rng(3)
    probe = make_controller(n, settings(n, 2))
    w_f_star = rng.normal(0.0, 0.5, probe.rbf.size)
    f = lambda x: float(w_f_star @ probe.rbf.activations(x))  # noqa: E731
    errors = {}
    for kappa in (0.0, 50.0):
        c = make_controller(n, settings(n, 2, composite_gain=kappa))
        closed_loop(c, n, 10.0, f=f, g=lambda x: 1.0)
        grid = [[a, b] for a in np.linspace(-0.5, 0.5, 5) for b in np.linspace(-0.5, 0.5, 5)]
        errors[kappa] = np.mean([abs(f(x) - float(c.w_f @ c.rbf.activations(x))) for x in grid])
    assert errors[50.0] < errors[0.0]


def test_the_eso_estimates_what_the_network_leaves():
    n = 2
    c = make_controller(n, settings(n, 2, uncertainty_estimator=1, eso_bandwidth=40.0, gamma_f=1e6, gamma_g=1e6))
    closed_loop(c, n, 6.0, f=lambda x: 0.7, g=lambda x: 1.0, reference=lambda t: [0.0, 0.0, 0.0])
    f_hat = float(c.w_f @ c.rbf.activations([0.0, 0.0]))  # near 0: the network adapts slowly here
    assert c.observer[n] == pytest.approx(0.7 - f_hat, abs=0.03)  # d = f - f_hat with g = g_hat = 1


def test_the_variants_states_round_trip():
    n = 2
    extra = dict(composite_gain=10.0, uncertainty_estimator=1, eso_bandwidth=20.0)
    a = make_controller(n, settings(n, 2, **extra))
    closed_loop(a, n, 1.0)
    state = a.get_state()
    assert len(state["composite"]) == 2 and len(state["observer"]) == n + 1
    b = make_controller(n, settings(n, 2, **extra))
    b.set_state(state)
    for k in range(100):
        x, yd = [0.1, 0.05 * k / 100], [0.0, 0.0, 0.0]
        assert a.step(x, yd, 1e-3) == b.step(x, yd, 1e-3)
    with pytest.raises(ControllerError):
        b.set_state({**state, "observer": [0.0]})


@pytest.mark.parametrize("name,value", [("composite_filter_s", 0.0), ("composite_gain", -1.0),
                                        ("uncertainty_estimator", 2)])
def test_bad_variant_parameters_are_refused_by_name(name, value):
    with pytest.raises(ControllerError) as err:
        make_controller(2, settings(2, 2, **{name: value}))
    assert err.value.variable == name
