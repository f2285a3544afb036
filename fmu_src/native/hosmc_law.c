/*
 * The controller's laws in C (see hosmc_law.h). Each function names the Python it follows; the order of
 * every floating-point operation is the Python one, numpy's pairwise summation included (np_sum).
 */
#include "hosmc_law.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define N HOSMC_N

static double comb(int n, int k) {
    double c = 1.0; /* exact: the values here are small integers */
    for (int i = 1; i <= k; i++) c = c * (n - k + i) / i;
    return c;
}

static double sign(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }
static double root(double v) { return v != 0.0 ? copysign(sqrt(fabs(v)), v) : 0.0; } /* base.root */
static double identity(double v) { return v; }
static double py_max(double a, double b) { return b > a ? b : a; } /* Python's max(a, b) */
static double py_min(double a, double b) { return b < a ? b : a; }

/* numpy's pairwise summation of a contiguous double array (umath loops: pairwise_sum), which w.sum() uses */
static double np_sum(const double *a, size_t n) {
    if (n < 8) {
        double res = 0.0;
        for (size_t i = 0; i < n; i++) res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        size_t i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    }
    size_t n2 = n / 2;
    n2 -= n2 % 8;
    return np_sum(a, n2) + np_sum(a + n2, n - n2);
}

/* --- the nominal model (nominal.py) ---------------------------------------------------------------------- */
static double effective_length(const double *p, double cos_t) {
    double m = p[P_nom_pole_mass_kg], total = p[P_nom_cart_mass_kg] + p[P_nom_pole_mass_kg];
    return p[P_nom_half_length_m] * (4.0 / 3.0 - m * cos_t * cos_t / total);
}

static double model_f(const HosmcLaw *law, const double *x) {
    const double *p = law->p;
    if ((int)p[P_nominal_model] != HOSMC_NOMINAL_CARTPOLE) return 0.0;
    double s = sin(x[0]), c = cos(x[0]), omega = x[1];
    double m = p[P_nom_pole_mass_kg], total = p[P_nom_cart_mass_kg] + p[P_nom_pole_mass_kg];
    return (p[P_nom_gravity_m_s2] * s - m * p[P_nom_half_length_m] * omega * omega * s * c / total) /
           effective_length(p, c);
}

static double model_g_at(const double *p, double theta) {
    if ((int)p[P_nominal_model] != HOSMC_NOMINAL_CARTPOLE) return p[P_g_0];
    double c = cos(theta);
    return c / (p[P_nom_cart_mass_kg] + p[P_nom_pole_mass_kg]) / effective_length(p, c);
}

static double bounded_gain(const HosmcLaw *law, const double *x) { /* Controller.bounded_gain */
    return py_min(law->g_max, py_max(law->g_min, model_g_at(law->p, x[0])));
}

/* --- set-up (Controller._setup and the laws' _setup) ---------------------------------------------------- */
void hosmc_law_setup(HosmcLaw *law, const double *params) {
    double *p = law->p;
    memcpy(p, params, sizeof law->p);
    law->n = N;
    law->law = (int)p[P_law];
    law->r = (int)p[P_r];
    int r = law->r;
    double pole = p[P_surface_pole]; /* parameters.surface_coefficients */
    for (int i = 0; i < N - 1; i++)
        law->lambdas[i] = pole > 0 ? comb(N, i + 1) * pow(pole, N - 1 - i) : p[P_LAMBDA(i)];
    law->lambda_i = pole > 0 ? pow(pole, N) : p[P_lambda_I];
    for (int j = 0; j < HOSMC_R_MAX - 1; j++) law->alphas[j] = p[P_ALPHA(j)];
    for (int i = 0; i < HOSMC_R_MAX; i++) law->k[i] = p[P_K(i)];
    law->eps2 = pow(p[P_eps], 2.0);
    law->u_max = p[P_u_max];
    law->g_min = p[P_g_min];
    law->g_max = p[P_g_max];
    for (int i = 0; i < r - 1; i++) law->zeta_c[i] = comb(r - 1, i) * pow(p[P_zeta_pole], r - 1 - i);
    law->g_prior = model_g_at(p, 0.0);
    double w = p[P_eso_bandwidth];
    for (int i = 1; i <= N + 1; i++) law->eso_gains[i - 1] = comb(N + 1, i) * pow(w, i);
}

/* rbf.RbfLayer: centres on a grid (np.linspace per axis, itertools.product order), the affine form */
static double linspace(double a, double b, int num, int i) {
    if (num == 1) return 0.5 * (a + b);
    if (i == num - 1) return b;
    double delta = b - a, step = delta / (num - 1);
    return step == 0.0 ? (double)i / (num - 1) * delta + a : i * step + a;
}

int hosmc_law_init(HosmcLaw *law, const double *params) {
    memset(law, 0, sizeof *law);
    hosmc_law_setup(law, params);
    const double *p = law->p;
    int inputs = (int)p[P_rbf_inputs], per_dim = (int)p[P_rbf_per_dim];
    size_t m = 1;
    for (int i = 0; i < inputs; i++) m *= (size_t)per_dim;
    double width = p[P_rbf_width];
    if (width == 0.0) { /* rbf.width_from_ranges */
        for (int i = 0; i < inputs; i++) width = py_max(width, p[P_RBF_HI(i)] - p[P_RBF_LO(i)]);
        if (width == 0.0) width = 1.0;
    }
    law->inputs = inputs;
    law->m = m;
    law->affine = calloc(m * (size_t)(inputs + 1), sizeof(double));
    law->weights = calloc(2 * m, sizeof(double));
    law->scratch = calloc(6 * m, sizeof(double)); /* psi, the new W_f and W_g, 3 m of projection work */
    if (!law->affine || !law->weights || !law->scratch) {
        hosmc_law_free(law);
        snprintf(law->why, sizeof law->why, "rbf_per_dim = %d: no memory for the %zu neurons", per_dim, m);
        return -1;
    }
    law->inv_width2 = 1.0 / (width * width);
    for (size_t l = 0; l < m; l++) {
        size_t rest = l;
        double centre[N], norm2 = 0.0;
        for (int i = inputs - 1; i >= 0; i--) { /* the last axis varies fastest */
            centre[i] = linspace(p[P_RBF_LO(i)], p[P_RBF_HI(i)], per_dim, (int)(rest % (size_t)per_dim));
            rest /= (size_t)per_dim;
        }
        for (int i = 0; i < inputs; i++) {
            law->affine[l * (inputs + 1) + i] = 2.0 * law->inv_width2 * centre[i];
            norm2 += centre[i] * centre[i];
        }
        law->affine[l * (inputs + 1) + inputs] = -law->inv_width2 * norm2;
    }
    return 0;
}

void hosmc_law_free(HosmcLaw *law) {
    free(law->affine);
    free(law->weights);
    free(law->scratch);
    law->affine = law->weights = law->scratch = NULL;
}

/* --- the surface (surface.py) and the reaching terms (base.py) ----------------------------------------- */
static double shared_term(const HosmcLaw *law, const double *e, const double *s, double yd_n) {
    double total = yd_n - law->lambda_i * e[0];
    for (int j = 1; j < law->r; j++) total += law->alphas[j - 1] * s[j];
    for (int i = 1; i < N; i++) total -= law->lambdas[i - 1] * e[i];
    return total;
}

static double cross_term(const HosmcLaw *law, const double *s) {
    int r = law->r;
    if (r < 3) return 0.0;
    double c = 0.0;
    for (int i = 0; i < r - 2; i++) c += law->k[i] * s[i] * s[i + 1];
    double top = s[r - 1];
    return c * top / (top * top + law->eps2);
}

/* (drive, reaching terms): the paper's law, or the zeta variant */
static double reaching(const HosmcLaw *law, const double *s, double (*switching)(double), double *terms) {
    int r = law->r;
    const double *k = law->k;
    if ((int)law->p[P_surface_variant] == HOSMC_SURFACE_ZETA) {
        double zeta = s[r - 1], dz = 0.0;
        for (int i = 0; i < r - 1; i++) {
            zeta += law->zeta_c[i] * s[i];
            dz += law->zeta_c[i] * s[i + 1];
        }
        *terms = dz + k[r - 1] * switching(zeta);
        return zeta;
    }
    double top = s[r - 1];
    double t = k[r - 1] * switching(top) + cross_term(law, s);
    if (r >= 2) t += k[r - 2] * s[r - 2];
    *terms = t;
    return top;
}

/* qc.quasi_continuous */
static double quasi_continuous(const double *e) {
    if (N == 1) return sign(e[0]);
    if (N == 2) {
        double r = sqrt(fabs(e[0])), den = fabs(e[1]) + r;
        return den != 0.0 ? (e[1] + copysign(r, e[0])) / den : 0.0;
    }
    double m = pow(fabs(e[0]), 2.0 / 3.0), inner = fabs(e[1]) + m;
    if (inner == 0.0) return sign(e[2]);
    double num = e[2] + 2.0 * (e[1] + copysign(m, e[0])) / sqrt(inner);
    return num / (fabs(e[2]) + 2.0 * sqrt(inner));
}

/* --- the projection of W_g (projection.py) --------------------------------------------------------------- */
static void rescale_into(double *w, size_t m, double room_down, double room_up, double *work) {
    for (size_t l = 0; l < m; l++) work[l] = fabs(w[l]);
    double total = np_sum(w, m), size = np_sum(work, m);
    double pos = 0.5 * (size + total), neg = 0.5 * (total - size);
    if (pos > room_up)
        for (size_t l = 0; l < m; l++)
            if (w[l] > 0.0) w[l] *= room_up / pos;
    if (neg < room_down)
        for (size_t l = 0; l < m; l++)
            if (w[l] < 0.0) w[l] *= room_down / neg;
}

static int descending(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x < y) - (x > y);
}

/* v (non-negative) onto {u >= 0 : sum u <= radius}, in place; `sorted` is work space of the same size */
static void l1_ball(double *v, size_t m, double radius, double *sorted) {
    if (np_sum(v, m) <= radius) return;
    if (radius <= 0.0) {
        for (size_t l = 0; l < m; l++) v[l] = 0.0;
        return;
    }
    memcpy(sorted, v, m * sizeof(double));
    qsort(sorted, m, sizeof(double), descending); /* the only sort: O(m log m), m fixed at init */
    double cumulative = 0.0, at_rho = 0.0;
    size_t rho = 0;
    for (size_t i = 0; i < m; i++) {
        cumulative += sorted[i];
        if (sorted[i] - (cumulative - radius) / (double)(i + 1) > 0.0) {
            rho = i;
            at_rho = cumulative;
        }
    }
    double theta = (at_rho - radius) / (double)(rho + 1);
    for (size_t l = 0; l < m; l++) {
        double d = v[l] - theta;
        v[l] = d >= 0.0 ? d : 0.0; /* np.maximum(v - theta, 0.0) */
    }
}

static void project_onto(double *w, size_t m, double room_down, double room_up, double *work) {
    double *positive = work, *negative = work + m, *sorted = work + 2 * m;
    for (size_t l = 0; l < m; l++) {
        positive[l] = w[l] > 0.0 ? w[l] : 0.0;
        negative[l] = -w[l] > 0.0 ? -w[l] : 0.0;
    }
    if (np_sum(positive, m) <= room_up && np_sum(negative, m) <= -room_down) return;
    l1_ball(positive, m, room_up, sorted);
    l1_ball(negative, m, -room_down, sorted);
    for (size_t l = 0; l < m; l++) w[l] = positive[l] - negative[l];
}

/* --- one sample (Controller.step) ---------------------------------------------------------------------- */
static int refuse(HosmcLaw *law, const char *variable, double value, const char *reason) {
    char text[40];
    hosmc_repr(value, text, sizeof text);
    snprintf(law->why, sizeof law->why, "%s = %s: %s", variable, text, reason);
    return -1;
}

void hosmc_law_outputs(const HosmcOutput *o, double *out) {
    out[0] = o->u;
    out[1] = o->e;
    out[2] = o->sigma;
    for (int j = 0; j < HOSMC_R_MAX; j++) out[3 + j] = o->s[j];
    out[7] = o->drive;
    out[8] = o->f_hat;
    out[9] = o->g_hat;
    out[10] = o->varsigma_hat;
}

int hosmc_law_step(HosmcLaw *law, const double *x, const double *yd, double h, HosmcOutput *out) {
    const double *p = law->p;
    int r = law->r;
    for (int i = 0; i < N; i++)
        if (!isfinite(x[i])) {
            char name[16];
            snprintf(name, sizeof name, "x[%d]", i + 1);
            return refuse(law, name, x[i], "input is not finite");
        }
    for (int i = 0; i <= N; i++)
        if (!isfinite(yd[i])) {
            char name[16];
            snprintf(name, sizeof name, "yd[%d]", i + 1);
            return refuse(law, name, yd[i], "input is not finite");
        }
    if (!(isfinite(h) && h >= 0.0)) return refuse(law, "step_size", h, "must be finite and non-negative");
    double e[N], s[HOSMC_R_MAX];
    for (int i = 0; i < N; i++) e[i] = x[i] - yd[i];
    double sigma = e[N - 1] + law->lambda_i * law->integral;
    for (int i = 0; i < N - 1; i++) sigma += law->lambdas[i] * e[i];
    double top = sigma;
    for (int j = 0; j < r - 1; j++) {
        top -= law->alphas[j] * law->z[j];
        s[j] = law->z[j];
    }
    s[r - 1] = top;

    /* the law's control (the laws' _control) */
    double u_raw, drive, f_est, g_est, terms, f_model = 0.0, *psi = law->scratch;
    int eso = 0;
    switch (law->law) {
    case HOSMC_LAW_DROSMC:
        f_est = model_f(law, x);
        g_est = bounded_gain(law, x);
        drive = reaching(law, s, sign, &terms);
        u_raw = (shared_term(law, e, s, yd[N]) - f_est - terms) / g_est;
        break;
    case HOSMC_LAW_PID:
        u_raw = -(p[P_kp] * e[0] + p[P_ki] * law->integral + p[P_kd] * (N > 1 ? e[1] : 0.0));
        drive = s[r - 1];
        f_est = g_est = 0.0;
        break;
    case HOSMC_LAW_QC_HOSM:
        drive = quasi_continuous(e);
        f_est = model_f(law, x);
        g_est = bounded_gain(law, x);
        u_raw = (yd[N] - f_est - p[P_qc_alpha] * drive) / g_est;
        break;
    case HOSMC_LAW_STA:
    case HOSMC_LAW_ESO_STA:
        drive = reaching(law, s, root, &terms);
        if (law->law == HOSMC_LAW_STA) {
            f_est = model_f(law, x);
            g_est = bounded_gain(law, x);
        } else {
            if (!law->observer_on) { /* started on the first measurement, d = 0 */
                for (int i = 0; i < N; i++) law->observer[i] = x[i];
                law->observer[N] = 0.0;
                law->observer_on = 1;
            }
            f_model = model_f(law, x); /* the observer estimates what the nominal model misses */
            f_est = f_model + law->observer[N];
            g_est = bounded_gain(law, x);
        }
        u_raw = (shared_term(law, e, s, yd[N]) - f_est - terms - law->v_sta) / g_est;
        break;
    default: { /* ARBFNN-CROSMC (hosmc_check refuses a law number this file does not know) */
        int inputs = law->inputs;
        double head2 = 0.0, v[N + 1];
        for (int i = 0; i < inputs; i++) {
            v[i] = x[i];
            head2 += x[i] * x[i];
        }
        v[inputs] = 1.0;
        double f_hat = 0.0, g_part = 0.0;
        for (size_t l = 0; l < law->m; l++) {
            double zl = 0.0;
            for (int i = 0; i <= inputs; i++) zl += law->affine[l * (inputs + 1) + i] * v[i];
            zl -= head2 * law->inv_width2;
            psi[l] = exp(zl < 0.0 ? zl : 0.0);
        }
        for (size_t l = 0; l < law->m; l++) {
            f_hat += law->weights[l] * psi[l];
            g_part += law->weights[law->m + l] * psi[l];
        }
        if ((int)p[P_f_prior] == HOSMC_PRIOR_NOMINAL) f_hat += model_f(law, x); /* arbfnn._control */
        double g_hat = law->g_prior + g_part;
        if ((int)p[P_g_projection] == HOSMC_G_CLIP) g_hat = py_min(law->g_max, py_max(law->g_min, g_hat));
        double n_term = shared_term(law, e, s, yd[N]);
        if ((int)p[P_reaching_law] == HOSMC_REACHING_TWISTING) {
            drive = reaching(law, s, root, &terms);
            terms += law->v_twist;
        } else {
            drive = reaching(law, s, identity, &terms);
        }
        eso = (int)p[P_uncertainty_estimator] == HOSMC_ESTIMATOR_ESO;
        if (eso && !law->observer_on) {
            for (int i = 0; i < N; i++) law->observer[i] = x[i];
            law->observer[N] = 0.0;
            law->observer_on = 1;
        }
        double estimate = eso ? law->observer[N] : law->varsigma_hat;
        u_raw = (n_term - f_hat - terms - estimate) / g_hat;
        f_est = f_hat;
        g_est = g_hat;
    }
    }
    if (!isfinite(u_raw)) return refuse(law, "u", u_raw, "the control law produced a non-finite value");
    int saturated = fabs(u_raw) > law->u_max;
    double u = py_max(-law->u_max, py_min(law->u_max, u_raw));

    /* every state after the step, computed before any is stored (surface.advanced, the laws' _adapted) */
    double integral = saturated ? law->integral : law->integral + h * e[0], z[HOSMC_R_MAX - 1];
    double check = integral;
    for (int j = 0; j < r - 1; j++) {
        z[j] = law->z[j] + h * s[j + 1];
        check += z[j];
    }
    double observer[N + 1], composite[2] = {0.0, 0.0}, vh = law->varsigma_hat, v_twist = law->v_twist;
    double v_sta = law->v_sta;
    double *weights = law->scratch + law->m; /* the new W_f, W_g: 2 m */
    int use_observer = law->law == HOSMC_LAW_ESO_STA || eso, use_composite = 0;
    if (use_observer) { /* eso_sta._adapted, arbfnn._observed */
        const double *o = law->observer;
        double innovation = x[0] - o[0];
        for (int i = 0; i < N; i++) observer[i] = o[i] + h * (o[i + 1] + law->eso_gains[i] * innovation);
        if (law->law == HOSMC_LAW_ESO_STA)
            observer[N - 1] += h * (f_model + g_est * u);
        else
            observer[N - 1] += h * (f_est + g_est * u);
        observer[N] = o[N] + h * law->eso_gains[N] * innovation;
    }
    if (law->law == HOSMC_LAW_STA || law->law == HOSMC_LAW_ESO_STA) {
        v_sta = saturated ? law->v_sta : law->v_sta + h * p[P_sta_beta] * sign(drive);
        check += v_sta;
    } else if (law->law == HOSMC_LAW_ARBFNN_CROSMC) {
        size_t m = law->m;
        memcpy(weights, law->weights, 2 * m * sizeof(double));
        if (law->composite_on) memcpy(composite, law->composite, sizeof composite);
        use_composite = p[P_composite_gain] != 0.0;
        if (!saturated) {
            double rate_f = h * drive * (1.0 / p[P_gamma_f]), rate_g = h * drive * u * (1.0 / p[P_gamma_g]);
            for (size_t l = 0; l < m; l++) {
                weights[l] = law->weights[l] + rate_f * psi[l];
                weights[m + l] = law->weights[m + l] + rate_g * psi[l];
            }
            vh = law->varsigma_hat + h * drive * (1.0 / p[P_gamma_delta]);
            if (use_composite) { /* arbfnn._composite */
                double kappa = p[P_composite_gain], tau = p[P_composite_filter_s], measured = x[N - 1];
                double prediction = f_est + g_est * u + law->varsigma_hat;
                double z_f = law->composite_on ? law->composite[0] : measured;
                double p_f = law->composite_on ? law->composite[1] : prediction;
                double eps = (measured - z_f) / tau - p_f;
                double psi2 = 0.0;
                for (size_t l = 0; l < m; l++) psi2 += psi[l] * psi[l];
                double step = h * kappa * eps / (1.0 + psi2 * (1.0 + u * u)), step_g = step * u;
                for (size_t l = 0; l < m; l++) {
                    weights[l] = weights[l] + step * psi[l];
                    weights[m + l] = weights[m + l] + step_g * psi[l];
                }
                vh = vh + step;
                double alpha = -expm1(-h / tau);
                composite[0] = z_f + alpha * (measured - z_f);
                composite[1] = p_f + alpha * (prediction - p_f);
            }
            int leakage = (int)p[P_leakage];
            if (leakage) {
                double rate = h * p[P_leakage_gain] * (leakage == HOSMC_LEAKAGE_E ? fabs(drive) : 1.0);
                for (size_t l = 0; l < 2 * m; l++) weights[l] -= rate * law->weights[l];
                vh -= rate * law->varsigma_hat;
            }
            int rule = (int)p[P_g_projection];
            if (rule != HOSMC_G_CLIP) {
                double down = law->g_min - law->g_prior, up = law->g_max - law->g_prior;
                double *work = law->scratch + 3 * m;
                if (rule == HOSMC_G_PROJECT)
                    project_onto(weights + m, m, down, up, work);
                else
                    rescale_into(weights + m, m, down, up, work);
            }
            if ((int)p[P_reaching_law] == HOSMC_REACHING_TWISTING)
                v_twist = law->v_twist + h * p[P_sta_beta] * sign(drive);
        }
        check += np_sum(weights, 2 * m) + vh + v_twist;
        if (use_composite && !saturated) check += composite[0] + composite[1];
    }
    if (use_observer)
        for (int i = 0; i <= N; i++) check += observer[i];
    if (!isfinite(check))
        return refuse(law, "state", check, "an internal state became non-finite; the step is refused");

    /* commit */
    law->integral = integral;
    for (int j = 0; j < r - 1; j++) law->z[j] = z[j];
    law->v_sta = v_sta;
    if (law->law == HOSMC_LAW_ARBFNN_CROSMC) {
        memcpy(law->weights, weights, 2 * law->m * sizeof(double));
        law->varsigma_hat = vh;
        law->v_twist = v_twist;
        if (use_composite && !saturated) {
            law->composite[0] = composite[0];
            law->composite[1] = composite[1];
            law->composite_on = 1;
        }
    }
    if (use_observer) memcpy(law->observer, observer, sizeof observer);

    out->u = u;
    out->e = e[0];
    out->sigma = sigma;
    for (int j = 0; j < HOSMC_R_MAX; j++) out->s[j] = j < r ? s[j] : 0.0;
    out->drive = drive;
    out->f_hat = f_est;
    out->g_hat = g_est;
    out->varsigma_hat = law->law == HOSMC_LAW_STA || law->law == HOSMC_LAW_ESO_STA ? law->v_sta
                        : (eso && law->observer_on ? law->observer[N] : law->varsigma_hat);
    out->saturated = saturated;
    return 0;
}
