/* The C law behind a ctypes-friendly face, for tests/test_native_law.py: one law instance per handle,
 * outputs as a flat array in ControlOutput's order (u, e, sigma, s_0..s_3, drive, f_hat, g_hat,
 * varsigma_hat, saturated). */
#include <stdlib.h>
#include <string.h>

#include "hosmc_law.h"

int probe_order(void) { return HOSMC_N; }
int probe_nparams(void) { return HOSMC_NPARAMS; }
const char *probe_param_name(int i) { return hosmc_param_names[i]; }
double probe_param_default(int i) { return hosmc_param_defaults[i]; }

void *probe_new(const double *params) {
    HosmcLaw *law = malloc(sizeof *law);
    if (law && hosmc_law_init(law, params) != 0) {
        free(law);
        return NULL;
    }
    return law;
}

int probe_step(void *handle, const double *x, const double *yd, double h, double *out) {
    HosmcOutput o;
    if (hosmc_law_step(handle, x, yd, h, &o) != 0) return -1;
    hosmc_law_outputs(&o, out);
    out[11] = o.saturated;
    return 0;
}

/* Every state of the law set from flat arrays (Python's get_state), so that a step starts where the
 * Python law's does: weights 2 m (W_f then W_g), composite 2 (used when composite_on), observer n + 1. */
void probe_set_state(void *handle, double integral, const double *z, const double *weights, double varsigma_hat,
                     double v_twist, double v_sta, int composite_on, const double *composite, int observer_on,
                     const double *observer) {
    HosmcLaw *law = handle;
    law->integral = integral;
    for (int j = 0; j < law->r - 1; j++) law->z[j] = z[j];
    memcpy(law->weights, weights, 2 * law->m * sizeof(double));
    law->varsigma_hat = varsigma_hat;
    law->v_twist = v_twist;
    law->v_sta = v_sta;
    law->composite_on = composite_on;
    memcpy(law->composite, composite, sizeof law->composite);
    law->observer_on = observer_on;
    memcpy(law->observer, observer, sizeof law->observer);
}

size_t probe_neurons(void *handle) { return ((HosmcLaw *)handle)->m; }

int probe_check(const double *params, char *why, size_t size) { return hosmc_check(params, why, size, NULL); }

const char *probe_why(void *handle) { return ((HosmcLaw *)handle)->why; }

void probe_free(void *handle) {
    hosmc_law_free(handle);
    free(handle);
}
