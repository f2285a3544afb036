"""The control-law core in process (no FMI): convergence for n = 1..3, r = 1..4, Lyapunov decrease,
g_hat bounds, saturation, the state round trip and input checks."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hosmc.fmu_src import ControllerError, make_controller
from hosmc.fmu_src.parameters import LAW_ARBFNN, LAW_DROSMC, LAW_PID, SURFACE_ZETA
from hosmc.fmu_src.projection import rescale_into
from tests.conftest import sine_reference

H = 1e-3


def hurwitz_surface(n: int) -> dict:
    """lambda_i, lambda_I of (p + 1)^n: the error dynamics behind sigma = const are stable."""
    values = {"lambda_I": 1.0}
    for i in range(n - 1):
        values[f"lambda_{i}"] = float(math.comb(n, i + 1))
    return values


def chain_gains(r: int, zeta: bool) -> dict:
    if zeta:
        return {f"k_{i}": (5.0 if i == r else 0.0) for i in range(1, 5)}
    ks = {1: (5.0,), 2: (4.0, 4.0), 3: (0.0, 3.0, 4.0), 4: (0.0, 0.0, 3.0, 4.0)}[r]
    return {f"k_{i + 1}": k for i, k in enumerate(ks)}


def settings(n: int, r: int, law: int = LAW_ARBFNN, zeta: bool = False, **extra) -> dict:
    v = dict(law=law, r=r, nominal_model=0, g_0=1.0, g_min=0.2, g_max=5.0, rbf_inputs=min(n, 2),
             gamma_f=1.0, gamma_g=1.0, gamma_delta=1.0, surface_variant=SURFACE_ZETA if zeta else 0, zeta_pole=2.0)
    v.update(hurwitz_surface(n))
    v.update({f"alpha_{j}": 1.0 for j in range(r - 1)})
    v.update(chain_gains(r, zeta))
    v.update(extra)
    return v


def plant_f(x):
    return 0.5 * math.sin(x[0])


def plant_g(x):
    return 1.0 + 0.2 * math.cos(x[0])


def closed_loop(controller, n: int, horizon_s: float, y0: float = 0.3, f=plant_f, g=plant_g, reference=None):
    """y^(n) = f(x) + g(x) u, RK4 over each step with u held; returns the outputs of every step."""
    reference = reference or (lambda t: sine_reference(t, n + 1))
    x = [y0] + [0.0] * (n - 1)
    outputs = []
    for k in range(round(horizon_s / H)):
        out = controller.step(x, reference(k * H), H)

        def rate(xx):
            return xx[1:] + [f(xx) + g(xx) * out.u]

        k1 = rate(x)
        k2 = rate([a + 0.5 * H * b for a, b in zip(x, k1)])
        k3 = rate([a + 0.5 * H * b for a, b in zip(x, k2)])
        k4 = rate([a + H * b for a, b in zip(x, k3)])
        x = [a + H / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        outputs.append(out)
    return outputs


def tail(values, fraction=0.1):
    values = np.abs(np.asarray(values))
    return values[int((1 - fraction) * len(values)):].max()


CASES = [(n, r) for n in (1, 2, 3) for r in (1, 2, 3, 4)]


@pytest.mark.parametrize("n,r", CASES)
def test_arbfnn_paper_law_drives_the_top_sliding_variable_to_zero(n, r):
    outs = closed_loop(make_controller(n, settings(n, r)), n, 15.0)
    e0 = abs(outs[0].e)
    assert tail([o.s[r - 1] for o in outs]) < 0.15 * e0  # the proved part: s^(r-1) -> 0 (Barbalat)
    if r <= 3:  # for r <= 3 the error integral absorbs the constant s leaves: e -> 0 as well
        assert tail([o.e for o in outs]) < 0.1 * e0


def test_paper_law_at_r4_leaves_s_drifting():
    """k_1 = k_2 = 0 leaves a double zero eigenvalue in the s chain (docs/control-laws.md): s drifts although
    s''' -> 0. This is the paper's law as written, kept as a documented limitation."""
    outs = closed_loop(make_controller(1, settings(1, 4)), 1, 15.0)
    assert abs(outs[-1].s[0]) > 3 * abs(outs[0].e)  # and still growing: s = 1.1 at 15 s, 1.8 at 20 s
    assert tail([o.s[3] for o in outs]) < 0.15 * abs(outs[0].e)


@pytest.mark.parametrize("n,r", [(n, r) for n, r in CASES if r >= 2])
def test_zeta_variant_drives_every_sliding_variable_and_the_error_to_zero(n, r):
    outs = closed_loop(make_controller(n, settings(n, r, zeta=True)), n, 15.0)
    e0 = abs(outs[0].e)
    assert tail([o.e for o in outs]) < 0.05 * e0
    for j in range(r):
        assert tail([o.s[j] for o in outs]) < 0.05 * e0


@pytest.mark.parametrize("law", [LAW_DROSMC, LAW_PID])
def test_baselines_track_on_the_nominal_plant(law):
    n, r = 2, 2
    extra = dict(kp=40.0, ki=10.0, kd=15.0) if law == LAW_PID else dict(k_2=3.0)
    outs = closed_loop(make_controller(n, settings(n, r, law=law, **extra)), n, 15.0,
                       f=lambda x: 0.0, g=lambda x: 1.0)
    assert tail([o.e for o in outs]) < 0.1 * abs(outs[0].e)


def lyapunov(controller, w_f_star, w_g_star, varsigma=0.0) -> float:
    """V of eq. 32 with W~ = W* - W_hat (r <= 2: no cross term)."""
    v = controller.values
    s = controller._last_s
    r = controller.r
    value = sum(0.5 * v[f"k_{i}"] * s[i - 1] ** 2 for i in range(1, r)) + 0.5 * s[r - 1] ** 2
    value += 0.5 * v["gamma_f"] * float(np.sum((w_f_star - controller.w_f) ** 2))
    value += 0.5 * v["gamma_g"] * float(np.sum((w_g_star - controller.w_g) ** 2))
    return value + 0.5 * v["gamma_delta"] * (varsigma - controller.varsigma_hat) ** 2


@pytest.mark.parametrize("r", [1, 2])
def test_lyapunov_function_decreases_on_a_plant_the_network_represents_exactly(r):
    """f = W_f*' Psi and g = g_0 + W_g*' Psi with no other uncertainty: V' = -k_r (s^(r-1))^2 <= 0."""
    n = 2
    c = make_controller(n, settings(n, r, g_min=0.3, g_max=3.0))
    rng = np.random.default_rng(7)
    w_f_star = rng.normal(0.0, 0.3, c.rbf.size)
    w_g_star = rng.uniform(-0.01, 0.01, c.rbf.size)  # keeps g well inside [g_min, g_max]: no projection
    f = lambda x: float(w_f_star @ c.rbf.activations(x))  # noqa: E731
    g = lambda x: 1.0 + float(w_g_star @ c.rbf.activations(x))  # noqa: E731
    values = []
    original = c.step

    def step(x, yd, h):
        e = c.surface.errors(x, yd)
        c._last_s = c.surface.evaluate(e)[1]
        values.append(lyapunov(c, w_f_star, w_g_star))
        return original(x, yd, h)

    c.step = step
    closed_loop(c, n, 8.0, f=f, g=g, reference=lambda t: [0.2, 0.0, 0.0])
    values = np.array(values)
    running_min = np.minimum.accumulate(values)
    assert values[-1] < 0.95 * values[0]  # the weight errors need not vanish (no persistent excitation)
    assert np.max(values - running_min) < 1e-3 * values[0]  # non-increasing up to the sampling error


def test_g_hat_stays_within_its_bounds_for_every_x():
    n = 2
    c = make_controller(n, settings(n, 2, g_min=0.8, g_max=1.3, gamma_g=0.01))
    outs = closed_loop(c, n, 5.0, g=lambda x: 0.2)  # the true gain is far below g_min: the law pushes W_g down
    grid = [[a, b] for a in np.linspace(-3, 3, 13) for b in np.linspace(-3, 3, 13)]
    g_hats = [c.g_prior + float(c.w_g @ c.rbf.activations(x)) for x in grid]
    assert min(g_hats) >= 0.8 - 1e-12 and max(g_hats) <= 1.3 + 1e-12
    assert all(0.8 - 1e-12 <= o.g_hat <= 1.3 + 1e-12 for o in outs)
    rooms = (0.8 - c.g_prior, 1.3 - c.g_prior)
    pushed_up = rescale_into(np.full(c.rbf.size, 1.0), *rooms)  # far outside: scaled back onto the bound
    pushed_down = rescale_into(np.full(c.rbf.size, -1.0), *rooms)
    assert c.g_prior + pushed_up.sum() == pytest.approx(1.3) and c.g_prior + pushed_down.sum() == pytest.approx(0.8)


def test_saturation_clips_u_holds_integral_and_adaptation_and_never_gives_nan():
    n = 2
    c = make_controller(n, settings(n, 2, u_max=0.5))
    outs = closed_loop(c, n, 3.0, y0=2.0)
    assert all(abs(o.u) <= 0.5 for o in outs)
    assert any(o.saturated for o in outs)
    assert all(math.isfinite(v) for o in outs for v in (o.u, o.e, o.sigma, o.f_hat, o.g_hat, o.varsigma_hat))
    frozen = make_controller(n, settings(n, 2, u_max=1e-3))
    before = frozen.get_state()
    frozen.step([2.0, 0.0], [0.0, 0.0, 0.0], H)
    after = frozen.get_state()
    assert after["integral"] == before["integral"] and after["W_f"] == before["W_f"]
    assert after["varsigma_hat"] == before["varsigma_hat"]


def test_state_round_trip_reproduces_the_trajectory():
    n = 2
    a = make_controller(n, settings(n, 3))
    closed_loop(a, n, 0.5)
    state = a.get_state()
    b = make_controller(n, settings(n, 3))
    b.set_state(state)
    for k in range(200):
        x, yd = [0.1 * math.cos(k * H), 0.05], sine_reference(k * H, 3)
        assert a.step(x, yd, H) == b.step(x, yd, H)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_by_name_and_changes_nothing(bad):
    c = make_controller(2, settings(2, 2))
    c.step([0.1, 0.0], [0.0, 0.0, 0.0], H)
    before = c.get_state()
    with pytest.raises(ControllerError) as err:
        c.step([0.1, 0.0], [0.0, bad, 0.0], H)
    assert err.value.variable == "yd[2]" and "yd[2]" in str(err.value)
    assert c.get_state() == before


@pytest.mark.parametrize("name,value,reason", [
    ("r", 0, ">= 1"), ("r", 5, "<= 4"), ("k_2", -1.0, ">= 0"), ("g_min", 0.0, "> 0"), ("gamma_f", 0.0, "> 0"),
    ("g_min", 20.0, "below g_max"), ("lambda_0", math.nan, "not finite"), ("rbf_width", -2.0, ">= 0"),
    ("law", 7, "one of"), ("r", 2.5, "not an integer"),
])
def test_invalid_parameter_is_named(name, value, reason):
    with pytest.raises(ControllerError) as err:
        make_controller(2, {name: value})
    assert err.value.variable == name and reason in str(err.value)


def test_cart_pole_nominal_model_needs_n_2():
    with pytest.raises(ControllerError) as err:
        make_controller(3, {"nominal_model": 1})
    assert err.value.variable == "nominal_model"


def test_cross_term_is_bounded():
    c = make_controller(1, settings(1, 3, k_1=2.0))
    eps = c.values["eps"]
    for top in np.linspace(-0.05, 0.05, 101):
        s = [0.3, -0.7, float(top)]
        assert abs(c._cross_term(s)) <= abs(2.0 * 0.3 * -0.7) / (2 * eps) + 1e-12


NEW_LAWS = [(4, dict(r=1, lambda_I=0.0, k_1=5.0, sta_beta=20.0)), (5, dict(qc_alpha=20.0)),
            (6, dict(r=1, lambda_I=0.0, k_1=5.0, sta_beta=20.0, eso_bandwidth=40.0))]
SURFACES = {1: {}, 2: {"lambda_0": 5.0}, 3: {"lambda_0": 4.0, "lambda_1": 4.0}}  # (p + 5), (p + 2)^2


@pytest.mark.parametrize("law,gains", NEW_LAWS)
@pytest.mark.parametrize("n", [1, 2, 3])
def test_the_state_of_the_art_laws_track_on_a_perturbed_plant(law, gains, n):
    values = dict(law=law, nominal_model=0, g_0=1.0, g_min=0.2, g_max=5.0, rbf_inputs=min(n, 2), **gains,
                  **SURFACES[n])
    outs = closed_loop(make_controller(n, values), n, 15.0, f=lambda x: 0.3 * math.sin(x[0]) + 0.2,
                       g=lambda x: 1.0 + 0.2 * math.cos(x[0]))
    # a sampled sign law (QC at n = 1) keeps a band of order qc_alpha h: 10 % of e(0) for all
    assert tail([o.e for o in outs]) < 0.1 * abs(outs[0].e)
    assert all(math.isfinite(o.u) for o in outs)


def test_quasi_continuous_law_is_refused_beyond_n_3():
    with pytest.raises(ControllerError, match="n <= 3"):
        make_controller(4, {"law": 5, "nominal_model": 0})


def test_eso_estimates_the_lumped_disturbance():
    n = 2
    c = make_controller(n, dict(law=6, nominal_model=0, g_0=1.0, r=1, lambda_0=5.0, lambda_I=0.0, k_1=5.0,
                                sta_beta=20.0, eso_bandwidth=60.0))
    closed_loop(c, n, 6.0, f=lambda x: 0.7, g=lambda x: 1.0, reference=lambda t: [0.0, 0.0, 0.0])
    assert c.z_eso[n] == pytest.approx(0.7, abs=0.02)  # d = f + (g - b0) u = 0.7


def test_eso_estimates_only_what_the_nominal_model_misses():
    """With the cart-pole model the observer's d is the plant's f - f_n: here a constant 0.7 added to the
    nominal plant itself (g = g_n), so z_{n+1} -> 0.7 and not the gravity term."""
    from hosmc.fmu_src.nominal import CartPoleModel

    n, model = 2, CartPoleModel()
    c = make_controller(n, dict(law=6, nominal_model=1, r=1, lambda_0=5.0, lambda_I=0.0, k_1=5.0, sta_beta=20.0,
                                eso_bandwidth=60.0))
    closed_loop(c, n, 6.0, f=lambda x: model.f(x) + 0.7, g=model.g, reference=lambda t: [0.0, 0.0, 0.0],
                y0=0.2)
    assert c.z_eso[n] == pytest.approx(0.7, abs=0.02)


@pytest.mark.parametrize("law,gains", NEW_LAWS)
def test_state_round_trip_of_the_new_laws(law, gains):
    a = make_controller(2, dict(law=law, **gains))
    closed_loop(a, 2, 0.3)
    b = make_controller(2, dict(law=law, **gains))
    b.set_state(a.get_state())
    for k in range(100):
        x, yd = [0.1 * math.cos(k * H), 0.05], sine_reference(k * H, 3)
        assert a.step(x, yd, H) == b.step(x, yd, H)


def test_the_nominal_prior_leaves_the_network_only_what_the_model_misses():
    """f_prior = 1: f_hat = f_n(x) + W_f' Psi. On a plant that is the nominal model itself the law starts right
    (a smaller error than learning f from zero weights), and the weights learn less."""
    from hosmc.fmu_src.nominal import CartPoleModel

    model, n = CartPoleModel(), 2
    runs = {}
    for prior in (0, 1):
        c = make_controller(n, dict(law=1, nominal_model=1, r=2, alpha_0=0.5, lambda_0=1.25, lambda_I=1.0, k_1=100.0,
                                    k_2=150.0, g_projection=1, f_prior=prior))
        outs = closed_loop(c, n, 3.0, f=model.f, g=model.g, reference=lambda t: [0.0, 0.0, 0.0], y0=0.1)
        runs[prior] = (sum(abs(o.e) for o in outs) * H, float(np.abs(c.weights[0]).sum()), outs[0].f_hat)
    assert runs[1][2] == pytest.approx(model.f([0.1, 0.0])) and runs[0][2] == 0.0
    assert runs[1][0] < runs[0][0] and runs[1][1] < runs[0][1]
