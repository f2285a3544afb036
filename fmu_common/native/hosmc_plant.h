/*
 * What the native plants share (the twin of fmu_common/plant.py): the model's record (its parameters and a
 * state of HOSMC_PLANT_STATES numbers, which are its outputs), the checks and retune words, the FMU-state
 * functions, the checks of a communication step's inputs and length, and the refusal of a state that left the
 * floats, in the Python plant's words. A plant file defines HOSMC_PLANT_STATES, includes this header, and gives
 * hosmc_plant_initial(params, state), hosmc_model_flags and hosmc_model_step.
 */
#ifndef HOSMC_PLANT_H
#define HOSMC_PLANT_H

#include <math.h>
#include <stdio.h>

#include "hosmc_model.h"

#include <string.h>

#define HOSMC_MAX_SUBSTEPS 1000000 /* plant.MAX_SUBSTEPS */

struct HosmcModel {
    double p[HOSMC_NPARAMS];
    double state[HOSMC_PLANT_STATES];
};

#include "hosmc_parameters_model.h"

static void hosmc_plant_initial(const double *params, double *state);

size_t hosmc_model_size(void) { return sizeof(HosmcModel); }

int hosmc_model_init(HosmcModel *m, const double *params, double start_s, double *outputs, unsigned char *flags,
                     char *why, size_t size) {
    (void)start_s, (void)why, (void)size; /* a plant starts from its parameters' state, at any time */
    memcpy(m->p, params, sizeof m->p);
    hosmc_plant_initial(params, m->state);
    memcpy(outputs, m->state, sizeof m->state);
    hosmc_model_flags(params, outputs, flags);
    return 0;
}

size_t hosmc_model_state_size(const HosmcModel *m) { return sizeof m->state; }

void hosmc_model_save(const HosmcModel *m, unsigned char *out) { memcpy(out, m->state, sizeof m->state); }

int hosmc_model_load(HosmcModel *m, const unsigned char *in, size_t size) {
    if (size != sizeof m->state) return -1;
    memcpy(m->state, in, sizeof m->state);
    return 0;
}

/* the new state made the model's and its outputs, the flags updated */
static void hosmc_plant_commit(HosmcModel *m, const double *state, double *outputs, unsigned char *flags) {
    memcpy(m->state, state, sizeof m->state);
    memcpy(outputs, state, sizeof m->state);
    hosmc_model_flags(m->p, outputs, flags);
}

/* The input names in the model description's order (the plant's INPUTS). */
static const char *hosmc_input_name(int i) {
    int seen = 0;
    for (int vr = 0; vr < HOSMC_NVRS; vr++)
        if (hosmc_vr_class[vr] == VR_INPUT && seen++ == i) return hosmc_vr_names[vr];
    return "?";
}

static const char *hosmc_output_name(int i) {
    int seen = 0;
    for (int vr = 0; vr < HOSMC_NVRS; vr++)
        if (hosmc_vr_class[vr] == VR_OUTPUT && seen++ == i) return hosmc_vr_names[vr];
    return "?";
}

/* PlantSlave.do_step's checks before the physics: -1 with the reason, or the RK4 substep count */
static long hosmc_plant_substeps(const double *inputs, double t, double h, double max_step, char *why, size_t size) {
    char text[48];
    for (int i = 0; i < HOSMC_NINPUTS; i++)
        if (!isfinite(inputs[i])) {
            hosmc_repr(inputs[i], text, sizeof text);
            snprintf(why, size, "at t = %g s: input %s = %s is not finite (state kept from the last good step)", t,
                     hosmc_input_name(i), text);
            return -1;
        }
    if (h > HOSMC_MAX_SUBSTEPS * max_step) {
        hosmc_repr(h, text, sizeof text);
        snprintf(why, size, "at t = %g s: communication step %s s would take more than %d RK4 substeps of "
                 "max_internal_step_s", t, text, HOSMC_MAX_SUBSTEPS);
        return -1;
    }
    double count = ceil(h / max_step - 1e-9);
    return count < 1.0 ? 1 : (long)count;
}

/* 0 when every new state is finite, else -1 naming the first that is not */
static int hosmc_plant_finite(const double *state, int size_state, double t, char *why, size_t size) {
    char text[48];
    for (int i = 0; i < size_state; i++)
        if (!isfinite(state[i])) {
            hosmc_repr(state[i], text, sizeof text);
            snprintf(why, size, "at t = %g s: state %s became %s (step refused, state kept from the last good step)",
                     t, hosmc_output_name(i), text);
            return -1;
        }
    return 0;
}

#endif
