"""The controller's parameters: one table that drives the FMU interface, its model description and validation.

Every parameter is declared once: the ones every law shares here, the ones a law adds in its own module
(`own_parameters`, laws/base.py), collected through the registry. The pythonfmu slave
registers these, the build step copies units and ranges into modelDescription.xml, and `validate` checks a
set of values before the control law is built, so an invalid value is reported by name instead of emitting
garbage.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..fmu_common.parameters import ParameterProblem, ParamSpec, check_values, power_problems
from .laws import registry
from .laws.registry import LAW_ARBFNN, LAW_DROSMC, LAW_ESO_STA, LAW_PID, LAW_QC, LAW_STA  # noqa: F401
from .nominal import NOMINAL_CARTPOLE, NOMINAL_CONSTANT, CartPoleModel, nominal_model_from_values

R_MAX = 4  # highest sliding order the FMU exposes gains for (alpha_0..alpha_{R_MAX-2}, k_1..k_{R_MAX})

SURFACE_PAPER, SURFACE_ZETA = 0, 1
LEAKAGE_NONE, LEAKAGE_SIGMA, LEAKAGE_E = 0, 1, 2
G_RESCALE, G_PROJECT, G_CLIP = 0, 1, 2  # g_projection (projection.py)
REACHING_LINEAR, REACHING_TWISTING = 0, 1  # reaching_law of the ARBFNN law
ESTIMATOR_INTEGRAL, ESTIMATOR_ESO = 0, 1  # uncertainty_estimator of the ARBFNN law
PRIOR_NONE, PRIOR_NOMINAL = 0, 1  # f_prior of the ARBFNN law


def parameter_specs(n: int) -> list[ParamSpec]:
    """All parameters of the controller FMU for system order n (the lambdas and RBF ranges depend on n)."""
    if n < 1:
        raise ValueError(f"system order n must be at least 1, got {n}")
    P = ParamSpec
    specs = [
        P("law", LAW_ARBFNN, registry.description(), kind="integer", min=min(registry.BY_NUMBER),
          max=max(registry.BY_NUMBER), tunable=False, type_name="Law",
          items=tuple((law.name, law.number, law.summary) for law in registry.LAWS)),
        P("r", 2, f"Sliding order r of the surface filter (eq. 4), 1..{R_MAX}", kind="integer", min=1, max=R_MAX,
          tunable=False),
        P("surface_variant", SURFACE_PAPER,
          "0 = the paper's law on s^(r-1); 1 = zeta variant: act on zeta = s^(r-1) + sum c_i s^(i), "
          "(p + zeta_pole)^(r-1) Hurwitz (not in the paper)", kind="integer", min=0, max=1, tunable=False),
        P("zeta_pole", 2.0, "Pole lambda_c of the zeta variant's Hurwitz polynomial (p + lambda_c)^(r-1)",
          unit="1/s", min=0.0, min_exclusive=True),
    ]
    alpha_defaults = (0.5, 1.0, 1.5)  # the paper's r = 2 alpha_0; p^2 + p + 0.5 and p^3 + 1.5 p^2 + p + 0.5 Hurwitz
    for j in range(R_MAX - 1):
        specs.append(P(f"alpha_{j}", alpha_defaults[j],
                       f"Surface filter coefficient alpha_{j} of s^({j}) in eq. 4 (used when r >= {j + 2})", min=0.0))
    for i in range(n - 1):  # n = 2: the paper's T1 surface; other n: all poles at -1, (p + 1)^n
        specs.append(P(f"lambda_{i}", (1.25 if i == 0 else 1.0) if n == 2 else float(math.comb(n, i + 1)),
                       f"Surface coefficient lambda_{i} of e^({i}) in eq. 4 (ignored when surface_pole > 0)", min=0.0))
    specs.append(P("lambda_I", 1.0, "Surface coefficient lambda_I of the error integral in eq. 4 (ignored when "
                   "surface_pole > 0)", min=0.0))
    specs.append(P("surface_pole", 0.0, "All n poles of the surface at -surface_pole: lambda_i = C(n, i+1) p^(n-1-i),"
                   " lambda_I = p^n (a control engineer's one knob); 0 = use lambda_i and lambda_I", unit="1/s",
                   min=0.0))
    k_defaults = (100.0, 150.0, 250.0, 250.0)  # the paper's r = 2 gains; k_3 = 250 its r = 3 reaching gain
    for i in range(1, R_MAX + 1):
        specs.append(P(f"k_{i}", k_defaults[i - 1],
                       f"Gain k_{i} of eqs. 18/24: the reaching gain k_r when r = {i}, the gain of s^({i - 1}) "
                       f"when r = {i + 1}, a cross-term weight when r > {i + 1}", min=0.0))
    specs += [
        P("eps", 0.01, "epsilon of the bounded cross term R = C s^(r-1) / ((s^(r-1))^2 + eps^2)", min=0.0,
          min_exclusive=True),
        P("u_max", 1.0e6, "Actuator saturation: -u_max <= u <= u_max, in the unit of u (default: effectively none, "
          "as in the paper)", min=0.0, min_exclusive=True),
        P("nominal_model", NOMINAL_CONSTANT,
          "Nominal model for DROSMC and for the ARBFNN prior g_0: 0 = constant gain (f_n = 0, g_n = g_0; the "
          "default: the controller assumes no plant), 1 = cart-pole of docs/plant-and-scenarios.md (needs n = 2)",
          kind="integer", min=0, max=1, tunable=False),
        P("g_0", 1.463, "Constant nominal input gain g_n (used when nominal_model = 0)", min=0.0, min_exclusive=True),
        P("nom_cart_mass_kg", CartPoleModel.cart_mass_kg, "Nominal cart mass m_c of the cart-pole model", unit="kg",
          min=0.0, min_exclusive=True),
        P("nom_pole_mass_kg", CartPoleModel.pole_mass_kg, "Nominal pole mass m of the cart-pole model", unit="kg",
          min=0.0, min_exclusive=True),
        P("nom_half_length_m", CartPoleModel.half_length_m, "Nominal pole half-length l of the cart-pole model",
          unit="m", min=0.0, min_exclusive=True),
        P("nom_gravity_m_s2", CartPoleModel.gravity_m_s2, "Nominal gravity g0 of the cart-pole model", unit="m/s2",
          min=0.0),
        P("g_min", 0.3, "Lower bound kept on g_hat (ARBFNN) and on the nominal g_n (DROSMC)", min=0.0,
          min_exclusive=True),
        P("g_max", 10.0, "Upper bound kept on g_hat and on g_n", min=0.0, min_exclusive=True),
    ]
    declared = {spec.name for spec in specs}
    for law in registry.LAWS:  # then what each law adds, in the registry's order (laws/base.py)
        for spec in registry.law_class(law.number).own_parameters(n):
            if spec.name not in declared:  # a subclass's inherited declaration is its parent's
                declared.add(spec.name)
                specs.append(spec)
    return specs


def default_values(n: int) -> dict[str, float]:
    """The default value of every parameter (the paper's T1 ARBFNN-C2SMC gains)."""
    return {s.name: s.default for s in parameter_specs(n)}


def validate(values: Mapping[str, float], n: int) -> list[ParameterProblem]:
    """Every problem with a set of parameter values (empty when they are usable)."""
    specs = {s.name: s for s in parameter_specs(n)}
    problems = check_values(specs.values(), values)
    if problems:
        return problems
    merged = {**{s.name: s.default for s in specs.values()}, **values}
    get = merged.__getitem__
    if get("g_min") >= get("g_max"):
        problems.append(ParameterProblem("g_min", get("g_min"), f"must be below g_max = {get('g_max')!r}"))
    problems += _nominal_problems(get, merged, n)
    problems += registry.law_class(int(get("law"))).problems(get, n)  # the chosen law's own checks
    overflowing = power_problems(get, [("eps", 2), ("surface_pole", n), ("zeta_pole", max(int(get("r")) - 1, 1))])
    if overflowing:  # the checks below compute those powers
        return problems + overflowing
    return problems + _hurwitz_problems(get, merged, n)


def _nominal_problems(get, merged: Mapping[str, float], n: int) -> list[ParameterProblem]:
    """The nominal model: the cart-pole needs n = 2 and a computable g_n(0) within [g_min, g_max]; the constant
    gain g_0 must lie within them."""
    if get("nominal_model") != NOMINAL_CARTPOLE:
        if not get("g_min") <= get("g_0") <= get("g_max"):
            return [ParameterProblem("g_0", get("g_0"), "must lie within [g_min, g_max]")]
        return []
    if n != 2:
        return [ParameterProblem("nominal_model", get("nominal_model"),
                                 f"the cart-pole model needs n = 2, this FMU has n = {n}")]
    try:
        g_prior = nominal_model_from_values(merged).g0_prior
    except ArithmeticError:  # masses or length so small that the model's terms underflow to zero
        g_prior = math.nan
    if not math.isfinite(g_prior):
        names = ("nom_cart_mass_kg", "nom_pole_mass_kg", "nom_half_length_m")
        return [ParameterProblem("nom_half_length_m", get("nom_half_length_m"), "the nominal g_n(0) cannot be "
                                 "computed from " + ", ".join(f"{k} = {get(k)!r}" for k in names))]
    if not get("g_min") <= g_prior <= get("g_max"):
        return [ParameterProblem("g_min", get("g_min"), f"the nominal g_n(0) = {g_prior:.4g} must lie within "
                                 f"[g_min, g_max] = [{get('g_min')!r}, {get('g_max')!r}]")]
    return []


def _hurwitz_problems(get, merged: Mapping[str, float], n: int) -> list[ParameterProblem]:
    """The surface polynomial (unless surface_pole places it) and the surface filter must be Hurwitz."""
    problems = []
    lambdas, lambda_i = surface_coefficients(merged, n)
    unstable = unstable_roots([1.0, *reversed(lambdas), lambda_i])
    if unstable and get("surface_pole") == 0:
        names = [f"lambda_{i}" for i in range(n - 1)] + ["lambda_I"]
        problems.append(ParameterProblem(names[0], get(names[0]), f"the surface polynomial p^{n} + ... with "
                                         f"{', '.join(f'{k} = {get(k)!r}' for k in names)} is not Hurwitz: roots "
                                         f"{_roots_text(unstable)} (set surface_pole > 0 for all poles at -p)"))
    r = int(get("r"))
    names = [f"alpha_{j}" for j in range(r - 1)]
    unstable = unstable_roots([1.0, *reversed([get(k) for k in names])])
    if r >= 2 and unstable:
        problems.append(ParameterProblem(names[0], get(names[0]), f"the surface filter polynomial p^{r - 1} + ... "
                                         f"with {', '.join(f'{k} = {get(k)!r}' for k in names)} is not Hurwitz: roots "
                                         f"{_roots_text(unstable)}"))
    return problems


def surface_coefficients(values: Mapping[str, float], n: int) -> tuple[list[float], float]:
    """lambda_0..lambda_{n-2} and lambda_I: from surface_pole when it is set (all poles at -p), else as given."""
    pole = values.get("surface_pole", 0.0)
    if pole > 0:
        return [math.comb(n, i + 1) * pole ** (n - 1 - i) for i in range(n - 1)], pole ** n
    return [values[f"lambda_{i}"] for i in range(n - 1)], values["lambda_I"]


def unstable_roots(coefficients: Sequence[float]) -> list[complex]:
    """The roots with a non-negative real part of the polynomial (highest power first). A zero constant
    coefficient means that term is unused (no integral, no s term): the polynomial's order drops."""
    trimmed = list(coefficients)
    while len(trimmed) > 1 and trimmed[-1] == 0.0:
        trimmed.pop()
    if len(trimmed) < 2:
        return []
    # sorted, so that a message names them in one order (the native FMU's checks give the same text)
    # (by the real part to 9 digits: a conjugate pair's real parts may differ in the last bit)
    return sorted((complex(z) for z in np.roots(trimmed) if z.real >= 0.0),
                  key=lambda z: (float(f"{z.real:.9g}"), z.imag))


def _roots_text(roots: list[complex]) -> str:
    return ", ".join(f"{z.real + 0.0:.3g}{z.imag:+.3g}j" if abs(z.imag) > 1e-12 else f"{z.real + 0.0:.3g}"
                     for z in roots)
