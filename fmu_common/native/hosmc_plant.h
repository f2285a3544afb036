/*
 * What the native plants share (the twin of fmu_common/plant.py): the checks of a communication step's
 * inputs and length, and the refusal of a state that left the floats, in the Python plant's words.
 */
#ifndef HOSMC_PLANT_H
#define HOSMC_PLANT_H

#include <math.h>
#include <stdio.h>

#include "hosmc_model.h"

#define HOSMC_MAX_SUBSTEPS 1000000 /* plant.MAX_SUBSTEPS */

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
