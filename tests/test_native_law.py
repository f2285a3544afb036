"""Back-to-back, one step: the C laws (fmu_src/native/hosmc_law.c) against the Python laws (fmu_src/laws/), the
readable reference. For every law and variant and n = 1..4, hypothesis draws parameter sets; each runs a
sequence of random states, references and steps (so that the adapted states are far from their start), and
every output of every step must agree to 1e-12 relative (of the output, or of the terms it is computed
from: see `close`), and every refusal must be the same, with the same message."""
from __future__ import annotations

import ctypes
import math
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hosmc.builder.native_header import NATIVE_SOURCES, write_params_header
from hosmc.fmu_src.laws import ControllerError, make_controller
from hosmc.fmu_src.laws.base import ParameterError
from hosmc.fmu_src.laws.registry import LAWS
from hosmc.fmu_src.parameters import default_values
from tests.conftest import ROOT

pytestmark = pytest.mark.integration
COMMON = ROOT / "fmu_common" / "native"

STEPS = 25  # per parameter set
PER_LAW = 10_000  # compared steps per law, over the orders it takes
RTOL = 1e-12
OUTPUTS = ("u", "e", "sigma", "s_0", "s_1", "s_2", "s_3", "drive", "f_hat", "g_hat", "varsigma_hat", "saturated")


@pytest.fixture(scope="session")
def probes(tmp_path_factory) -> dict[int, ctypes.CDLL]:
    """The C law compiled for n = 1..4 (as the native FMU compiles it: C99, no contraction into FMAs)."""
    libs = {}
    for n in range(1, 5):
        folder = tmp_path_factory.mktemp(f"native_law_n{n}")
        write_params_header(folder, n)
        lib = folder / "probe.so"
        subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-fPIC",
                        "-shared", f"-I{folder}", f"-I{NATIVE_SOURCES}", f"-I{COMMON}",
                        str(NATIVE_SOURCES / "hosmc_law.c"), str(NATIVE_SOURCES / "hosmc_check.c"),
                        str(COMMON / "hosmc_text.c"),
                        str(ROOT / "tests" / "native" / "law_probe.c"), "-o", str(lib), "-lm"], check=True)
        cdll = ctypes.CDLL(str(lib))
        cdll.probe_new.restype = ctypes.c_void_p
        cdll.probe_new.argtypes = [ctypes.POINTER(ctypes.c_double)]
        cdll.probe_step.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double),
                                    ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
        cdll.probe_why.restype = ctypes.c_char_p
        cdll.probe_why.argtypes = [ctypes.c_void_p]
        cdll.probe_free.argtypes = [ctypes.c_void_p]
        cdll.probe_neurons.restype = ctypes.c_size_t
        cdll.probe_neurons.argtypes = [ctypes.c_void_p]
        double_p = ctypes.POINTER(ctypes.c_double)
        cdll.probe_set_state.argtypes = [ctypes.c_void_p, ctypes.c_double, double_p, double_p, ctypes.c_double,
                                         ctypes.c_double, ctypes.c_double, ctypes.c_int, double_p, ctypes.c_int,
                                         double_p]
        cdll.probe_check.argtypes = [double_p, ctypes.c_char_p, ctypes.c_size_t]
        cdll.probe_param_name.restype = ctypes.c_char_p
        cdll.probe_param_default.restype = ctypes.c_double
        libs[n] = cdll
    return libs


def test_the_generated_table_is_the_python_one(probes):
    for n, lib in probes.items():
        defaults = default_values(n)
        names = [lib.probe_param_name(i).decode() for i in range(lib.probe_nparams())]
        assert lib.probe_order() == n and names == list(defaults)
        assert [lib.probe_param_default(i) for i in range(len(names))] == [float(v) for v in defaults.values()]


def _poly(poles: list[float]) -> list[float]:
    """The coefficients of prod (p + a) after the leading 1: Hurwitz by construction."""
    return [float(c) for c in np.poly([-a for a in poles])[1:]] if poles else []


def draw_parameters(rng: np.random.Generator, n: int, law: int) -> dict:
    """A random valid-looking parameter set of one law, its variants switched on at random."""
    log = lambda lo, hi: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))  # noqa: E731
    r = int(rng.integers(1, 5))
    v: dict = {"law": law, "r": r, "surface_variant": int(rng.integers(0, 2)), "zeta_pole": log(0.5, 10.0),
               "eps": log(1e-3, 1.0), "u_max": log(1.0, 500.0) if rng.random() < 0.3 else 1e6}
    for j, a in enumerate(reversed(_poly([log(0.3, 5.0) for _ in range(r - 1)]))):
        v[f"alpha_{j}"] = a
    if rng.random() < 0.5:
        v["surface_pole"] = log(0.2, 20.0)
    else:
        coefficients = _poly([log(0.3, 5.0) for _ in range(n)])
        v["lambda_I"] = coefficients[-1]
        for i in range(n - 1):
            v[f"lambda_{i}"] = coefficients[n - 2 - i]
    for i in range(1, 5):
        v[f"k_{i}"] = log(0.1, 5000.0)
    v["g_min"], v["g_max"] = rng.uniform(0.1, 1.0), rng.uniform(2.0, 10.0)
    v["g_0"] = rng.uniform(v["g_min"], v["g_max"])
    if n == 2 and rng.random() < 0.5:
        v.update(nominal_model=1, nom_cart_mass_kg=rng.uniform(0.5, 2.0), nom_pole_mass_kg=rng.uniform(0.05, 0.3),
                 nom_half_length_m=rng.uniform(0.3, 1.0), nom_gravity_m_s2=rng.uniform(0.0, 12.0))
    v.update(kp=log(0.1, 500.0), ki=log(0.01, 100.0), kd=log(0.1, 200.0), sta_beta=log(0.1, 500.0),
             qc_alpha=log(1.0, 500.0), eso_bandwidth=log(5.0, 300.0))
    if law == 1:
        inputs = int(rng.integers(1, n + 1))
        v.update(gamma_f=log(0.01, 10.0), gamma_g=log(0.01, 10.0), gamma_delta=log(0.005, 10.0),
                 leakage=int(rng.integers(0, 3)), leakage_gain=log(1e-3, 0.5), g_projection=int(rng.integers(0, 3)),
                 reaching_law=int(rng.integers(0, 2)), composite_gain=0.0 if rng.random() < 0.5 else log(0.01, 100),
                 composite_filter_s=log(0.005, 0.1), uncertainty_estimator=int(rng.integers(0, 2)),
                 f_prior=int(rng.integers(0, 2)),
                 rbf_inputs=inputs, rbf_per_dim=int(rng.integers(1, 6 if inputs < 4 else 4)),
                 rbf_width=0.0 if rng.random() < 0.3 else log(0.3, 4.0))
        for i in range(1, n + 1):
            v[f"rbf_lo[{i}]"], v[f"rbf_hi[{i}]"] = rng.uniform(-2.0, 0.0), rng.uniform(0.0, 2.0)
            if rng.random() < 0.1:
                v[f"rbf_hi[{i}]"] = v[f"rbf_lo[{i}]"]  # a point: linspace's zero step
    return v


def close(c: float, p: float, scale: float) -> bool:
    """Equal to RTOL of the larger of the value and `scale`, the size of the terms it is computed from:
    the C sums in order where numpy's matrix products (BLAS) may not, so a cancellation keeps the terms'
    rounding, not the result's."""
    return c == p or abs(c - p) <= RTOL * max(abs(p), scale)


def _doubles(values) -> ctypes.Array:
    values = [float(v) for v in values]
    return (ctypes.c_double * max(len(values), 1))(*values)


def sync_state(lib: ctypes.CDLL, handle, python, n: int) -> None:
    """The C law's states made the Python law's: each step then starts from the same state, and what is
    compared is one step, not the drift of a sequence."""
    state = python.get_state()
    m = lib.probe_neurons(handle)
    weights = list(state.get("W_f", [0.0] * m)) + list(state.get("W_g", [0.0] * m))
    composite = list(state.get("composite", [])) or [0.0, 0.0]
    observer = list(state.get("observer", [])) or list(state.get("z_eso", [])) or [0.0] * (n + 1)
    observer_on = bool(state.get("observer")) or bool(state.get("eso_started", False))
    lib.probe_set_state(handle, state["integral"], _doubles(state["z"]), _doubles(weights),
                        state.get("varsigma_hat", 0.0), state.get("v_twist", 0.0), state.get("v_sta", 0.0),
                        int(bool(state.get("composite"))), _doubles(composite), int(observer_on), _doubles(observer))


def compare_sequence(lib: ctypes.CDLL, n: int, values: dict, seed: int) -> int:
    """Both laws over STEPS random samples, each step from the same state (sync_state); the number of steps
    compared (a parameter set both refuse: 0)."""
    try:
        python = make_controller(n, values)
    except ParameterError:
        return 0
    params = default_values(n)
    params.update(values)
    array = (ctypes.c_double * len(params))(*[float(v) for v in params.values()])
    handle = lib.probe_new(array)
    assert handle, "the C law refused a set the Python law takes"
    rng = np.random.default_rng(seed)
    out = (ctypes.c_double * 12)()
    try:
        for step in range(STEPS):
            scale_x = 10.0 if rng.random() < 0.1 else 0.5
            x = [float(v) for v in rng.normal(0.0, scale_x, n)]
            yd = [float(v) for v in rng.normal(0.0, 0.2, n + 1)]
            if rng.random() < 0.02:  # a refused input
                x[int(rng.integers(0, n))] = float(rng.choice([math.nan, math.inf, -math.inf]))
            h = float(rng.choice([1e-4, 1e-3, 5e-3, 0.02]))
            sync_state(lib, handle, python, n)
            try:
                expected = python.step(x, yd, h)
            except ControllerError as err:
                assert lib.probe_step(handle, (ctypes.c_double * n)(*x), (ctypes.c_double * (n + 1))(*yd), h, out) \
                    == -1, f"step {step}: Python refused ({err}), C did not"
                assert lib.probe_why(handle).decode() == str(err), f"step {step}"
                continue
            status = lib.probe_step(handle, (ctypes.c_double * n)(*x), (ctypes.c_double * (n + 1))(*yd), h, out)
            assert status == 0, f"step {step}: C refused: {lib.probe_why(handle).decode()}"
            s = list(expected.s) + [0.0] * (4 - len(expected.s))
            wanted = [expected.u, expected.e, expected.sigma, *s, expected.drive, expected.f_hat, expected.g_hat,
                      expected.varsigma_hat, float(expected.saturated)]
            terms = max([abs(v) for v in wanted[:11]] + [abs(v) for v in x] + [1.0])
            for name, c, p in zip(OUTPUTS, out, wanted):
                assert close(c, p, terms if name in ("u", "f_hat", "g_hat", "varsigma_hat") else abs(p)), \
                    f"step {step}: {name} C {c!r} Python {p!r} (law {values['law']}, n {n}, {values})"
        return STEPS
    finally:
        lib.probe_free(handle)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
@pytest.mark.parametrize("law", [law.number for law in LAWS])
def test_one_step_equals_the_python_law(probes, law, n):
    orders = 3 if law == 5 else 4
    if n > orders:
        pytest.skip("the quasi-continuous law is written for n <= 3 (both refuse n = 4)")
    required = math.ceil(PER_LAW / orders)
    compared = []

    @settings(max_examples=math.ceil(required / STEPS / 0.7), deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(st.integers(0, 2 ** 32 - 1))
    def check(seed: int) -> None:
        rng = np.random.default_rng(seed)
        compared.append(compare_sequence(probes[n], n, draw_parameters(rng, n, law), seed + 1))

    check()
    assert sum(compared) >= required  # the sets both laws refuse are not counted


def spoil(rng: np.random.Generator, values: dict, n: int) -> dict:
    """One to three of the mistakes a user makes, put into a parameter set."""
    spoiled = dict(values)
    names = list(default_values(n))
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(0, 9))
        name = str(rng.choice(names))
        if kind == 0:
            spoiled[name] = float(rng.choice([math.nan, math.inf, -math.inf]))
        elif kind == 1:
            spoiled[name] = -float(rng.uniform(0.0, 5.0))  # below a minimum, mostly
        elif kind == 2:
            spoiled[name] = float(rng.uniform(0.0, 100.0))  # an integer parameter given a fraction, mostly
        elif kind == 3:
            spoiled["g_min"], spoiled["g_max"] = spoiled.get("g_max", 10.0), spoiled.get("g_min", 0.3)
        elif kind == 4:
            spoiled["lambda_I" if rng.random() < 0.5 else "alpha_0"] = -float(rng.uniform(0.01, 3.0))
            spoiled["surface_pole"] = 0.0
        elif kind == 5:
            spoiled["rbf_lo[1]"], spoiled["rbf_hi[1]"] = 1.0, -1.0
        elif kind == 6:
            spoiled["nominal_model"] = 1
        elif kind == 7:
            spoiled["eso_bandwidth"], spoiled["uncertainty_estimator"] = 1e200, 1
        else:
            spoiled["g_0"] = float(rng.uniform(10.0, 20.0))
    return spoiled


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_every_refusal_of_a_parameter_set_is_worded_as_the_python_one(probes, n):
    """hosmc_check.c against parameters.validate: the same sets refused, with the same text (3,000 sets)."""
    from hosmc.fmu_src.laws.base import checked

    lib, names = probes[n], list(default_values(n))
    rng = np.random.default_rng(n)
    refused = 0
    for _ in range(750):
        values = draw_parameters(rng, n, int(rng.integers(1, 7)))
        if rng.random() < 0.8:
            values = spoil(rng, values, n)
        merged = {**default_values(n), **values}
        merged = {k: (int(v) if isinstance(default_values(n)[k], int) and float(v).is_integer() else v)
                  for k, v in merged.items()}
        try:
            checked(merged, n)
            expected = ""
        except ParameterError as err:
            expected = str(err)
            refused += 1
        why = ctypes.create_string_buffer(8192)
        count = lib.probe_check(_doubles(merged[k] for k in names), why, 8192)
        assert why.value.decode() == expected, merged
        assert (count > 0) == bool(expected)
    assert refused > 300  # most spoiled sets are refused: the texts were compared
