/*
 * The signal source as a native model (hosmc_model.h): fmu_common/signals.py's Constant, Step, Pulse, Ramp and
 * Sine operation for operation, with the Python slave's outputs y[1..k] (the signal and its first k - 1
 * derivatives) at the start time after initialization, then at the end of each step. No inputs, no flags.
 * The signal follows its tunable parameters from the step after they change.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hosmc_model.h"

#define TOL_S 1e-9 /* signals._TOL_S: t = k h lands on the intended side of a switching time */
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

struct HosmcModel {
    double p[HOSMC_NPARAMS];
};

#include "hosmc_parameters_model.h"

size_t hosmc_model_size(void) { return sizeof(HosmcModel); }

/* signals.<Kind>.derivative(t, order) of the signal the parameters describe (signal_slave.signal_of) */
static double derivative(const double *p, double t, int order) {
    switch ((int)p[P_kind]) {
    case 0: /* Constant */
        return order == 0 ? p[P_amplitude] : 0.0;
    case 1: /* Step */
        if (order) return 0.0;
        return p[P_initial] + (t + TOL_S >= p[P_time_s] ? p[P_amplitude] : 0.0);
    case 2: { /* Pulse */
        int on = t + TOL_S >= p[P_time_s] && t + TOL_S < p[P_time_s] + p[P_duration_s];
        return on && order == 0 ? p[P_amplitude] : 0.0;
    }
    case 3: { /* Ramp; end_time_s >= 1e300 is never (signal_of) */
        double end = p[P_end_time_s] >= 1e300 ? HUGE_VAL : p[P_end_time_s];
        int active = t + TOL_S >= p[P_time_s];
        if (order == 0) return active ? p[P_slope_per_s] * fmax(0.0, fmin(t, end) - p[P_time_s]) : 0.0;
        if (order == 1) return active && t < end ? p[P_slope_per_s] : 0.0;
        return 0.0;
    }
    default: { /* Sine */
        double w = p[P_frequency_rad_s];
        double value = p[P_amplitude] * pow(w, (double)order) * sin(w * t + p[P_phase_rad] + order * M_PI / 2);
        return value + (order == 0 ? p[P_offset] : 0.0);
    }
    }
}

static void publish(const double *p, double t, double *outputs) {
    for (int i = 0; i < HOSMC_NOUTPUTS; i++) outputs[i] = derivative(p, t, i);
}

int hosmc_model_init(HosmcModel *m, const double *params, double start_s, double *outputs, unsigned char *flags,
                     char *why, size_t size) {
    (void)flags, (void)why, (void)size;
    memcpy(m->p, params, sizeof m->p);
    publish(m->p, start_s, outputs);
    return 0;
}

int hosmc_model_step(HosmcModel *m, const double *inputs, double t, double h, double *outputs,
                     unsigned char *flags, char *why, size_t size) {
    (void)inputs, (void)flags, (void)why, (void)size;
    publish(m->p, t + h, outputs);
    return 0;
}

void hosmc_model_flags(const double *params, const double *outputs, unsigned char *flags) {
    (void)params, (void)outputs, (void)flags;
}

/* no state beyond the parameters and the outputs, which the FMU state keeps already */
size_t hosmc_model_state_size(const HosmcModel *m) {
    (void)m;
    return 0;
}

void hosmc_model_save(const HosmcModel *m, unsigned char *out) { (void)m, (void)out; }

int hosmc_model_load(HosmcModel *m, const unsigned char *in, size_t size) {
    (void)m, (void)in;
    return size == 0 ? 0 : -1;
}
