"""Property-based tests (hypothesis) that try to break both FMUs through fmpy: random inputs (finite,
non-finite, huge, tiny), random parameters in and out of range, random step sizes. Derandomized, so CI
sees the same examples every run."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hosmc.errors import SimulationError
from hosmc.fmu_src.parameters import parameter_specs, validate
from hosmc.plant_fmu.parameters import PARAMETERS as PLANT_PARAMETERS
from hosmc.plant_fmu.parameters import check_parameters
from tests.conftest import opened

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
NASTY = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 5e-324, 0.0, -0.0])
VALUE = st.one_of(st.floats(-10, 10), NASTY)
CONTROLLER_INPUTS = ["x[1]", "x[2]", "yd[1]", "yd[2]", "yd[3]"]
TUNED = [s for s in parameter_specs(2) if s.name in ("r", "k_1", "k_2", "gamma_f", "g_min", "g_max", "u_max",
                                                       "lambda_0", "alpha_0", "rbf_per_dim", "law", "eps",
                                                       # the variants: each changes the law's hot path
                                                       "g_projection", "reaching_law", "composite_gain",
                                                       "composite_filter_s", "uncertainty_estimator",
                                                       "eso_bandwidth", "surface_pole", "surface_variant",
                                                       "zeta_pole", "sta_beta")]


@st.composite
def controller_parameters(draw):
    params = {}
    for spec in draw(st.lists(st.sampled_from(TUNED), max_size=4, unique_by=lambda s: s.name)):
        if spec.kind == "integer":
            params[spec.name] = draw(st.integers(-2, 6))
        else:
            params[spec.name] = draw(st.one_of(st.floats(-5, 500), NASTY))
    return params


def finite_outputs(slave) -> bool:
    return all(math.isfinite(v) for v in slave.read())


def names_a_variable(detail: str, names) -> bool:
    return any(name in detail for name in names)


@SETTINGS
@given(params=controller_parameters(),
       steps=st.lists(st.tuples(st.lists(VALUE, min_size=5, max_size=5), st.floats(1e-6, 0.05)), max_size=12))
def test_controller_never_emits_garbage(controller_fmu, params, steps):
    problems = validate({**{s.name: s.default for s in parameter_specs(2)}, **params}, 2)
    try:
        with opened(controller_fmu, params) as slave:
            assert not problems, f"accepted invalid parameters {problems}"
            vrs = [slave.vr(n) for n in CONTROLLER_INPUTS]
            initial, t = slave.get_state(), 0.0
            for values, h in steps:
                slave.set_real(vrs, values)
                try:
                    slave.step(t, h)
                    t += h
                except SimulationError as err:
                    assert err.status == "error"
                    assert names_a_variable(err.detail, CONTROLLER_INPUTS + ["u =", "state"])
                    assert not all(math.isfinite(v) for v in values) or "u =" in err.detail or "state" in err.detail
                    assert finite_outputs(slave)  # a refused step: never a NaN output
                    slave.set_state(initial)  # FMI 2.0's way on after an error
                assert finite_outputs(slave)
    except SimulationError as err:
        assert problems, f"refused valid parameters: {err}"
        assert err.status == "error" and err.function == "fmi2ExitInitializationMode"
        assert names_a_variable(err.detail, [p.name for p in problems])


@st.composite
def plant_parameters(draw):
    names = draw(st.lists(st.sampled_from([p.name for p in PLANT_PARAMETERS]), max_size=3, unique=True))
    return {name: draw(st.one_of(st.floats(-2, 20), NASTY)) for name in names}


@SETTINGS
@given(params=plant_parameters(),
       steps=st.lists(st.tuples(st.lists(VALUE, min_size=3, max_size=3), st.floats(1e-6, 0.05)), max_size=12))
def test_plant_never_emits_garbage(plant_fmu, params, steps):
    values = {s.name: s.default for s in PLANT_PARAMETERS}
    values.update(params)
    problems = check_parameters(values)
    tiny_substep = 0 < values["max_internal_step_s"] < 1e-5
    try:
        with opened(plant_fmu, params) as slave:
            assert not problems
            vrs = [slave.vr(n) for n in ("F", "tau_d", "F_d")]
            initial, t = slave.get_state(), 0.0
            for inputs, h in steps if not tiny_substep else steps[:2]:
                slave.set_real(vrs, inputs)
                try:
                    slave.step(t, h)
                    t += h
                except SimulationError as err:
                    assert err.status == "error"
                    assert names_a_variable(err.detail, ["F", "tau_d", "F_d", "became", "communication step"])
                    assert finite_outputs(slave)
                    slave.set_state(initial)
                assert finite_outputs(slave)
    except SimulationError as err:
        assert problems and err.status == "error"
        assert names_a_variable(err.detail, [p.split()[1] for p in problems])


@SETTINGS
@given(params=st.fixed_dictionaries({"k_2": st.floats(10, 300), "gamma_f": st.floats(0.1, 5),
                                     "r": st.integers(1, 4), "law": st.integers(1, 3)}),
       inputs=st.lists(st.lists(st.floats(-1, 1), min_size=5, max_size=5), min_size=2, max_size=30),
       split=st.integers(0, 29), h=st.floats(1e-4, 0.01))
def test_state_restore_reproduces_the_saved_trajectory(controller_fmu, params, inputs, split, h):
    split = min(split, len(inputs) - 1)
    with opened(controller_fmu, params) as slave:
        vrs = [slave.vr(n) for n in CONTROLLER_INPUTS]

        def run(values, start):
            rows = []
            for k, v in enumerate(values, start):
                slave.set_real(vrs, v)
                slave.step(k * h, h)
                rows.append(slave.read())
            return rows

        run(inputs[:split], 0)
        state = slave.get_state()
        first = run(inputs[split:], split)
        slave.set_state(state)  # back to split * h
        assert run(inputs[split:], split) == first


def test_an_instance_that_failed_can_be_reset_and_reused(controller_fmu):
    with opened(controller_fmu, {"k_2": 60.0}) as slave:
        slave.set_real([slave.vr("x[1]")], [math.nan])
        try:
            slave.step(0.0, 1e-3)
        except SimulationError:
            pass
        slave.release()  # the instance is kept; the next instantiate resets it (fmi2Reset): start values again
        slave.instantiate(0.0, 10.0, {})
        slave.set_real([slave.vr("x[1]")], [0.1])
        slave.step(0.0, 1e-3)
        after_reset = slave.read()
    with opened(controller_fmu) as fresh:
        fresh.set_real([fresh.vr("x[1]")], [0.1])
        fresh.step(0.0, 1e-3)
        assert fresh.read() == after_reset


def test_instances_are_independent(controller_fmu):
    def run(slave, k):
        slave.set_real([slave.vr("x[1]"), slave.vr("x[2]")], [0.1 * math.cos(k * 0.01), 0.02])
        slave.step(k * 1e-3, 1e-3)
        return slave.read()

    with opened(controller_fmu, {"k_2": 60.0}, name="a") as a, opened(controller_fmu, {"k_2": 240.0}, name="b") as b:
        interleaved_a, interleaved_b = [], []
        for k in range(200):
            interleaved_a.append(run(a, k))
            interleaved_b.append(run(b, k))
    with opened(controller_fmu, {"k_2": 60.0}, name="a") as a:
        alone_a = [run(a, k) for k in range(200)]
    with opened(controller_fmu, {"k_2": 240.0}, name="b") as b:
        alone_b = [run(b, k) for k in range(200)]
    assert interleaved_a == alone_a and interleaved_b == alone_b and alone_a != alone_b


def test_a_crafted_serialized_state_is_refused_not_run(controller_fmu, tmp_path):
    marker = tmp_path / "pwned"
    payload = f"cos\nsystem\n(S'touch {marker}'\ntR.".encode()  # a pickle that would run a command
    with opened(controller_fmu) as slave:
        for data in (payload, b"[1, 2]", b'{"params": 3}'):
            try:
                state = slave.deserialize_state(data)
                slave.set_state(state)
                raise AssertionError("a crafted state was accepted")
            except SimulationError as err:
                assert err.status == "error" and "state refused" in err.detail
        slave.set_real([slave.vr("x[1]")], [0.1])
        slave.step(0.0, 1e-3)  # still a working instance
        assert finite_outputs(slave)
    assert not marker.exists()


ANY_SPEC = [s for s in parameter_specs(2) if s.tunable or s.kind == "integer"]


@st.composite
def any_parameters(draw):
    params = {}
    for spec in draw(st.lists(st.sampled_from(ANY_SPEC), max_size=6, unique_by=lambda s: s.name)):
        params[spec.name] = draw(st.integers(-2, 7)) if spec.kind == "integer" else \
            draw(st.one_of(st.floats(-5, 500), NASTY))
    return params


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # nasty values meet numpy (inf * 0): the step is refused
@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(params=any_parameters(),
       steps=st.lists(st.tuples(st.lists(VALUE, min_size=5, max_size=5), st.floats(1e-6, 0.05)), max_size=8))
def test_the_law_in_process_refuses_by_name_or_runs_finite(params, steps):
    """Every parameter, nasty values included, in process (fast, so many cases): the law is built exactly
    when validation finds no problem, and a step gives finite outputs or a ControllerError."""
    from hosmc.fmu_src import ControllerError, default_values, make_controller

    problems = validate({**default_values(2), **params}, 2)
    try:
        controller = make_controller(2, params)
    except ControllerError as err:
        assert problems and err.variable == problems[0].name
        return
    assert not problems
    for values, h in steps:
        try:
            out = controller.step(values[:2], values[2:], h)
        except ControllerError:
            continue
        assert all(math.isfinite(v) for v in (out.u, out.e, out.sigma, out.drive, out.f_hat, out.g_hat,
                                               out.varsigma_hat))


@pytest.mark.parametrize("fmu_name", ["ArbfnnHosmc", "CartPole", "Duffing"])
def test_a_state_refused_midway_leaves_nothing_restored(fmu_dir, fmu_name):
    """Issue 29, M9: an integer too large for a double deep in a crafted state (after fields the restore sets
    first) is refused, and the instance steps on exactly as an untouched twin does."""
    import json

    fmu = fmu_dir / f"{fmu_name}.fmu"
    with opened(fmu, name="a") as a, opened(fmu, name="b") as b:
        inputs = [n for n, v in a.variables.items() if v.causality == "input" and v.type == "Real"]
        for slave in (a, b):
            slave.set_real([slave.vr(inputs[0])], [0.1])
            slave.step(0.0, 1e-3)
        state = json.loads(a.serialize_state(a.get_state()).decode())
        crafted = json.loads(json.dumps(state))
        first = next(iter(crafted))  # the field restored first: changed, so a half restore would show
        crafted[first] = 7 if isinstance(crafted[first], (int, float)) else type(crafted[first])()

        def leaves(node, path=()):  # the numbers of the state, in the order the restore meets them
            items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
            for key, value in items:
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    yield (*path, key)
                yield from leaves(value, (*path, key))

        *parents, last = list(leaves(crafted))[-1]
        holder = crafted
        for key in parents:
            holder = holder[key]
        holder[last] = 1.2345678e-301  # a marker, then written as an integer no double holds
        text = json.dumps(crafted).replace("1.2345678e-301", str(10 ** 400))
        assert str(10 ** 400) in text
        with pytest.raises(SimulationError) as err:
            a.set_state(a.deserialize_state(text.encode()))
        assert err.value.status == "error" and "state refused" in err.value.detail
        for slave in (a, b):
            slave.step(1e-3, 1e-3)
        assert a.read() == b.read()
