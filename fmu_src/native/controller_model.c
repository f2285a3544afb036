/*
 * The controller as a native model (hosmc_model.h): the laws of hosmc_law.c behind the shared front, with
 * the Python slave's words (fmu_src/arbfnn_hosmc_slave.py). Inputs: x[1..n] then yd[1..n+1]; outputs: u, e,
 * sigma, s_0..s_3, drive, f_hat, g_hat, varsigma_hat; flag: saturated.
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "hosmc_law.h"
#include "hosmc_model.h"

#define N HOSMC_N
#define LONG_STEP_S 0.1 /* arbfnn_hosmc_slave.LONG_STEP_S */

struct HosmcModel {
    HosmcLaw law;
    int warned_long_step;
};

typedef struct { /* the law's states in an FMU state (its set-up follows from the parameters) */
    uint64_t neurons;
    double integral, z[HOSMC_R_MAX - 1], varsigma_hat, v_twist, v_sta, composite[2], observer[N + 1];
    int32_t composite_on, observer_on;
} LawStates;

size_t hosmc_model_size(void) { return sizeof(HosmcModel); }

int hosmc_model_check(const double *params, char *why, size_t size, HosmcProblem *first) {
    return hosmc_check(params, why, size, first);
}

int hosmc_model_init(HosmcModel *m, const double *params, double start_s, double *outputs, unsigned char *flags,
                     char *why, size_t size) {
    (void)start_s; /* the law's outputs are zero until its first step, whenever it starts */
    if (hosmc_law_init(&m->law, params) != 0) {
        snprintf(why, size, "%s", m->law.why);
        return -1;
    }
    m->warned_long_step = 0;
    memset(outputs, 0, HOSMC_NOUTPUTS * sizeof(double)); /* _ZERO_OUTPUT until the first step */
    flags[0] = 0;
    return 0;
}

void hosmc_model_free(HosmcModel *m) { hosmc_law_free(&m->law); }

void hosmc_model_retune(HosmcModel *m, const double *params) { hosmc_law_setup(&m->law, params); }

void hosmc_model_retune_refused(char *out, size_t size, const char *all, const HosmcProblem *first, double t) {
    (void)all;
    snprintf(out, size, "parameter %s = %s refused at t = %g: %s (previous values kept)",
             hosmc_param_names[first->index], first->value, t, first->reason);
}

int hosmc_model_step(HosmcModel *m, const double *inputs, double t, double h, double *outputs,
                     unsigned char *flags, char *why, size_t size) {
    HosmcOutput o;
    if (hosmc_law_step(&m->law, inputs, inputs + N, h, &o) != 0) {
        snprintf(why, size, "at t = %g s: %s (state and output kept from the last good step)", t, m->law.why);
        return -1;
    }
    hosmc_law_outputs(&o, outputs);
    flags[0] = (unsigned char)o.saturated;
    if (h > LONG_STEP_S && !m->warned_long_step) {
        m->warned_long_step = 1;
        snprintf(why, size, "at t = %g s: a communication step of %g s is far beyond what a sampled sliding-mode "
                 "law is made for (above %g s; its sampled-data stability needs roughly k_r g h < 2, 1-2 ms for "
                 "the paper's gains); the step is taken, and this is said once", t, h, LONG_STEP_S);
        return 1;
    }
    return 0;
}

void hosmc_model_flags(const double *params, const double *outputs, unsigned char *flags) {
    (void)params, (void)outputs, (void)flags; /* saturated follows the steps only */
}

size_t hosmc_model_state_size(const HosmcModel *m) { return sizeof(LawStates) + 2 * m->law.m * sizeof(double); }

void hosmc_model_save(const HosmcModel *m, unsigned char *out) {
    const HosmcLaw *law = &m->law;
    LawStates s;
    memset(&s, 0, sizeof s);
    s.neurons = law->m;
    s.integral = law->integral;
    memcpy(s.z, law->z, sizeof s.z);
    s.varsigma_hat = law->varsigma_hat;
    s.v_twist = law->v_twist;
    s.v_sta = law->v_sta;
    memcpy(s.composite, law->composite, sizeof s.composite);
    memcpy(s.observer, law->observer, sizeof s.observer);
    s.composite_on = law->composite_on;
    s.observer_on = law->observer_on;
    memcpy(out, &s, sizeof s);
    memcpy(out + sizeof s, law->weights, 2 * law->m * sizeof(double));
}

int hosmc_model_load(HosmcModel *m, const unsigned char *in, size_t size) {
    HosmcLaw *law = &m->law;
    LawStates s;
    if (size != hosmc_model_state_size(m)) return -1;
    memcpy(&s, in, sizeof s);
    if (s.neurons != law->m) return -1;
    law->integral = s.integral;
    memcpy(law->z, s.z, sizeof law->z);
    law->varsigma_hat = s.varsigma_hat;
    law->v_twist = s.v_twist;
    law->v_sta = s.v_sta;
    memcpy(law->composite, s.composite, sizeof law->composite);
    memcpy(law->observer, s.observer, sizeof law->observer);
    law->composite_on = s.composite_on;
    law->observer_on = s.observer_on;
    memcpy(law->weights, in + sizeof s, 2 * law->m * sizeof(double));
    return 0;
}
