/*
 * The cart-pole as a native model (hosmc_model.h): plant_fmu/dynamics.py operation for operation, behind the
 * shared front, with the Python plant's words (fmu_common/plant.py). Inputs F, tau_d, F_d; outputs x_cart,
 * v_cart, theta, omega (the state); flag fallen.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hosmc_model.h"
#define HOSMC_PLANT_STATES 4
#include "hosmc_plant.h"

void hosmc_model_flags(const double *params, const double *outputs, unsigned char *flags) {
    flags[0] = fabs(outputs[2]) > params[P_fall_limit_rad]; /* a NaN limit: not fallen */
}

static void hosmc_plant_initial(const double *params, double *state) {
    state[0] = params[P_x_0_m];
    state[1] = params[P_v_0_m_s];
    state[2] = params[P_theta_0_rad];
    state[3] = params[P_omega_0_rad_s];
}

/* dynamics.dynamics: d/dt [x_cart, v_cart, theta, omega]; -1 where Python's math.sin(inf) raises */
static int dynamics(const double *p, const double *s, const double *inputs, double *d) {
    double v = s[1], theta = s[2], omega = s[3];
    if (isinf(theta)) return -1;
    double force = inputs[0], tau_d = inputs[1], f_d = inputs[2];
    double m = p[P_pole_mass_kg], l = p[P_half_length_m];
    double total = p[P_cart_mass_kg] + m;
    double sn = sin(theta), c = cos(theta);
    double push = force + f_d - p[P_cart_friction_N_s_m] * v - m * l * omega * omega * sn;
    double length = l * (4.0 / 3.0 - m * c * c / total);
    double alpha = (p[P_gravity_m_s2] * sn + c * push / total - p[P_pivot_damping_N_m_s] * omega / (m * l) +
                    tau_d / (m * l)) / length;
    double accel = (force + f_d - p[P_cart_friction_N_s_m] * v + m * l * (alpha * c - omega * omega * sn)) / total;
    d[0] = v;
    d[1] = accel;
    d[2] = omega;
    d[3] = alpha;
    return 0;
}

int hosmc_model_step(HosmcModel *m, const double *inputs, double t, double h, double *outputs,
                     unsigned char *flags, char *why, size_t size) {
    long count = hosmc_plant_substeps(inputs, t, h, m->p[P_max_internal_step_s], why, size);
    if (count < 0) return -1;
    double dt = h / (double)count, half = 0.5 * dt, sixth = dt / 6.0, s[4], k1[4], k2[4], k3[4], k4[4], y[4];
    memcpy(s, m->state, sizeof s);
    for (long i = 0; i < count; i++) { /* dynamics.rk4_advance */
        int bad = dynamics(m->p, s, inputs, k1);
        for (int j = 0; j < 4; j++) y[j] = s[j] + half * k1[j];
        bad |= bad ? 0 : dynamics(m->p, y, inputs, k2);
        for (int j = 0; j < 4 && !bad; j++) y[j] = s[j] + half * k2[j];
        bad |= bad ? 0 : dynamics(m->p, y, inputs, k3);
        for (int j = 0; j < 4 && !bad; j++) y[j] = s[j] + dt * k3[j];
        bad |= bad ? 0 : dynamics(m->p, y, inputs, k4);
        if (bad) {
            snprintf(why, size, "at t = %g s: the state became non-finite (math domain error); step refused, state "
                     "kept from the last good step", t);
            return -1;
        }
        for (int j = 0; j < 4; j++) s[j] += sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
    if (hosmc_plant_finite(s, 4, t, why, size)) return -1;
    hosmc_plant_commit(m, s, outputs, flags);
    return 0;
}
