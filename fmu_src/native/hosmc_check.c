/*
 * The controller's parameter checks in C: the twin of fmu_src/parameters.py `validate` (with
 * fmu_common/parameters.py `check_values` and the laws' `problems`), message for message, so that the native
 * FMU refuses what the Python FMU refuses, in the same words. The ranges come from the generated table.
 */
#include <complex.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hosmc_law.h"
#include "hosmc_text.h"

#define N HOSMC_N


static void r_text(int index, const double *p, char *out, size_t size) { hosmc_shown(index, p[index], out, size); }

/* power_problems: float(v) ** power overflows */
static void powers(HosmcProblems *pr, const double *p, const int *indices, const int *exponents, int count) {
    for (int i = 0; i < count; i++)
        if (!isfinite(pow(p[indices[i]], exponents[i])))
            hosmc_problem(pr, indices[i], p, "too large: the law computes its power %d, which overflows a double", exponents[i]);
}

static double digits9(double v) {
    char text[32];
    snprintf(text, sizeof text, "%.9g", v);
    return strtod(text, NULL);
}

/* The roots of a polynomial (highest power first) by Durand-Kerner, polished; those with a non-negative real
 * part, sorted by (real, imaginary), as parameters.unstable_roots gives them. */
static int unstable_roots(const double *coefficients, int count, double complex *out) {
    while (count > 1 && coefficients[count - 1] == 0.0) count--;
    int degree = count - 1;
    if (degree < 1) return 0;
    double complex z[16], a[17];
    for (int i = 0; i <= degree; i++) a[i] = coefficients[i] / coefficients[0];
    for (int i = 0; i < degree; i++) z[i] = cpow(0.4 + 0.9 * I, i);
    for (int iteration = 0; iteration < 2000; iteration++) {
        double change = 0.0;
        for (int i = 0; i < degree; i++) {
            double complex value = 1.0, denominator = 1.0;
            for (int k = 1; k <= degree; k++) value = value * z[i] + a[k];
            for (int j = 0; j < degree; j++)
                if (j != i) denominator *= z[i] - z[j];
            double complex step = value / denominator;
            z[i] -= step;
            change = fmax(change, cabs(step));
        }
        if (change < 1e-15) break;
    }
    int found = 0;
    for (int i = 0; i < degree; i++) {
        double complex root = fabs(cimag(z[i])) < 1e-12 * fmax(1.0, cabs(z[i])) ? creal(z[i]) : z[i];
        if (creal(root) >= 0.0) out[found++] = root;
    }
    for (int i = 1; i < found; i++) /* insertion sort by (the real part to 9 digits, the imaginary part) */
        for (int j = i; j > 0 && (digits9(creal(out[j])) < digits9(creal(out[j - 1])) ||
                                  (digits9(creal(out[j])) == digits9(creal(out[j - 1])) &&
                                   cimag(out[j]) < cimag(out[j - 1])));
             j--) {
            double complex t = out[j];
            out[j] = out[j - 1];
            out[j - 1] = t;
        }
    return found;
}

static void roots_text(const double complex *roots, int count, char *out, size_t size) {
    size_t used = 0;
    for (int i = 0; i < count && used < size; i++) {
        double re = creal(roots[i]) + 0.0, im = cimag(roots[i]);
        int k = fabs(im) > 1e-12 ? snprintf(out + used, size - used, "%s%.3g%+.3gj", i ? ", " : "", re, im)
                                 : snprintf(out + used, size - used, "%s%.3g", i ? ", " : "", re);
        used += k > 0 ? (size_t)k : 0;
    }
}

static void hurwitz(HosmcProblems *pr, const double *p, const HosmcLaw *c) {
    char names[1024], roots[512], value[48];
    double complex found[16];
    double coefficients[N + 1];
    coefficients[0] = 1.0;
    for (int i = 0; i < N - 1; i++) coefficients[1 + i] = c->lambdas[N - 2 - i];
    coefficients[N] = c->lambda_i;
    int count = N + 1 <= 16 ? unstable_roots(coefficients, N + 1, found) : 0;
    if (count && p[P_surface_pole] == 0.0) {
        size_t used = 0;
        for (int i = 0; i < N; i++) {
            int index = i < N - 1 ? P_LAMBDA(i) : P_lambda_I;
            r_text(index, p, value, sizeof value);
            used += (size_t)snprintf(names + used, sizeof names - used, "%s%s = %s", i ? ", " : "",
                                     hosmc_param_names[index], value);
        }
        roots_text(found, count, roots, sizeof roots);
        hosmc_problem(pr, N > 1 ? P_LAMBDA(0) : P_lambda_I, p, "the surface polynomial p^%d + ... with %s is not Hurwitz: roots "
            "%s (set surface_pole > 0 for all poles at -p)", N, names, roots);
    }
    int r = (int)p[P_r];
    double filter[HOSMC_R_MAX];
    filter[0] = 1.0;
    for (int j = 0; j < r - 1; j++) filter[1 + j] = p[P_ALPHA(r - 2 - j)];
    count = unstable_roots(filter, r, found);
    if (r >= 2 && count) {
        size_t used = 0;
        for (int j = 0; j < r - 1; j++) {
            r_text(P_ALPHA(j), p, value, sizeof value);
            used += (size_t)snprintf(names + used, sizeof names - used, "%s%s = %s", j ? ", " : "",
                                     hosmc_param_names[P_ALPHA(j)], value);
        }
        roots_text(found, count, roots, sizeof roots);
        hosmc_problem(pr, P_ALPHA(0), p, "the surface filter polynomial p^%d + ... with %s is not Hurwitz: roots %s", r - 1,
            names, roots);
    }
}

static double nominal_g0(const double *p) {
    double total = p[P_nom_cart_mass_kg] + p[P_nom_pole_mass_kg];
    double length = p[P_nom_half_length_m] * (4.0 / 3.0 - p[P_nom_pole_mass_kg] * 1.0 * 1.0 / total);
    if (total == 0.0 || length == 0.0) return NAN; /* Python: ZeroDivisionError */
    return 1.0 / total / length;
}

int hosmc_check(const double *p, char *why, size_t size, HosmcProblem *first) {
    HosmcProblems pr = {why, size, 0, 0, first};
    why[0] = '\0';
    char a[48], b[48], c[48];
    hosmc_check_all(&pr, p);
    if (pr.count) return pr.count;
    if (p[P_g_min] >= p[P_g_max]) {
        hosmc_repr(p[P_g_max], a, sizeof a);
        hosmc_problem(&pr, P_g_min, p, "must be below g_max = %s", a);
    }
    if ((int)p[P_nominal_model] != HOSMC_NOMINAL_CARTPOLE) { /* _nominal_problems */
        if (!(p[P_g_min] <= p[P_g_0] && p[P_g_0] <= p[P_g_max])) hosmc_problem(&pr, P_g_0, p, "must lie within [g_min, g_max]");
    } else if (N != 2) {
        hosmc_problem(&pr, P_nominal_model, p, "the cart-pole model needs n = 2, this FMU has n = %d", N);
    } else {
        double g0 = nominal_g0(p);
        if (!isfinite(g0)) {
            hosmc_repr(p[P_nom_cart_mass_kg], a, sizeof a);
            hosmc_repr(p[P_nom_pole_mass_kg], b, sizeof b);
            hosmc_repr(p[P_nom_half_length_m], c, sizeof c);
            hosmc_problem(&pr, P_nom_half_length_m, p, "the nominal g_n(0) cannot be computed from nom_cart_mass_kg = %s, "
                "nom_pole_mass_kg = %s, nom_half_length_m = %s", a, b, c);
        } else if (!(p[P_g_min] <= g0 && g0 <= p[P_g_max])) {
            hosmc_repr(p[P_g_min], a, sizeof a);
            hosmc_repr(p[P_g_max], b, sizeof b);
            hosmc_problem(&pr, P_g_min, p, "the nominal g_n(0) = %.4g must lie within [g_min, g_max] = [%s, %s]", g0, a, b);
        }
    }
    int law = (int)p[P_law]; /* the chosen law's own problems */
    if (law != HOSMC_LAW_ARBFNN_CROSMC && law != HOSMC_LAW_DROSMC && law != HOSMC_LAW_PID && law != HOSMC_LAW_STA &&
        law != HOSMC_LAW_QC_HOSM && law != HOSMC_LAW_ESO_STA)
        hosmc_problem(&pr, P_law, p, "this law has no native (C) implementation yet: use the Python FMU (implementation = "
            "\"python\"), or port it to fmu_src/native/hosmc_law.c");
    int eso[] = {P_eso_bandwidth}, eso_power[] = {N + 1};
    if (law == HOSMC_LAW_ARBFNN_CROSMC) {
        for (int i = 0; i < N; i++)
            if (p[P_RBF_LO(i)] > p[P_RBF_HI(i)]) {
                hosmc_repr(p[P_RBF_HI(i)], a, sizeof a);
                hosmc_problem(&pr, P_RBF_LO(i), p, "must not exceed rbf_hi[%d] = %s", i + 1, a);
            }
        if ((int)p[P_uncertainty_estimator] == HOSMC_ESTIMATOR_ESO) powers(&pr, p, eso, eso_power, 1);
    } else if (law == HOSMC_LAW_ESO_STA) {
        powers(&pr, p, eso, eso_power, 1);
    } else if (law == HOSMC_LAW_QC_HOSM && N > 3) {
        hosmc_problem(&pr, P_law, p, "the quasi-continuous law is written for n <= 3, this FMU has n = %d", N);
    }
    int r = (int)p[P_r];
    int indices[] = {P_eps, P_surface_pole, P_zeta_pole}, exponents[] = {2, N, r - 1 > 1 ? r - 1 : 1};
    int before = pr.count;
    powers(&pr, p, indices, exponents, 3);
    if (pr.count > before) return pr.count;
    HosmcLaw coefficients; /* on the stack: a retune while stepping allocates nothing */
    hosmc_law_setup(&coefficients, p);
    hurwitz(&pr, p, &coefficients);
    return pr.count;
}
