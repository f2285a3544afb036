/*
 * The Duffing oscillator as a native model (hosmc_model.h): duffing_fmu/dynamics.py operation for operation,
 * behind the shared front, with the Python plant's words. Inputs F, F_d; outputs x, v; flag fallen.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hosmc_model.h"
#define HOSMC_PLANT_STATES 2
#include "hosmc_plant.h"

void hosmc_model_flags(const double *params, const double *outputs, unsigned char *flags) {
    flags[0] = fabs(outputs[0]) > params[P_position_limit_m];
}

static void hosmc_plant_initial(const double *params, double *state) {
    state[0] = params[P_x_0_m];
    state[1] = params[P_v_0_m_s];
}

static double acceleration(const double *p, double x, double v, double force) { /* dynamics.acceleration */
    double spring = p[P_stiffness_N_m] * x + p[P_hardening_N_m3] * x * x * x;
    double friction = p[P_damping_N_s_m] * v + p[P_coulomb_N] * tanh(v / p[P_stribeck_velocity_m_s]);
    return (force - spring - friction) / p[P_mass_kg];
}

int hosmc_model_step(HosmcModel *m, const double *inputs, double t, double h, double *outputs,
                     unsigned char *flags, char *why, size_t size) {
    long count = hosmc_plant_substeps(inputs, t, h, m->p[P_max_internal_step_s], why, size);
    if (count < 0) return -1;
    const double *p = m->p;
    double force = inputs[0] + inputs[1], dt = h / (double)count, half = 0.5 * dt, sixth = dt / 6.0;
    double x = m->state[0], v = m->state[1];
    for (long i = 0; i < count; i++) { /* dynamics.rk4_advance */
        double a1 = acceleration(p, x, v, force);
        double a2 = acceleration(p, x + half * v, v + half * a1, force);
        double v2 = v + half * a1;
        double a3 = acceleration(p, x + half * v2, v + half * a2, force);
        double v3 = v + half * a2;
        double a4 = acceleration(p, x + dt * v3, v + dt * a3, force);
        double v4 = v + dt * a3;
        x += sixth * (v + 2.0 * v2 + 2.0 * v3 + v4);
        v += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    }
    double s[2] = {x, v};
    if (hosmc_plant_finite(s, 2, t, why, size)) return -1;
    hosmc_plant_commit(m, s, outputs, flags);
    return 0;
}
