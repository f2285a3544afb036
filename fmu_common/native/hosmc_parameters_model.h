/*
 * What a native model whose record is its parameters (HosmcModel with a member `double p[HOSMC_NPARAMS]`)
 * gives for the parameter part of hosmc_model.h: nothing to free, a retune that takes the new values as they
 * are, and the refusal of a retune in the Python slave's words. The plants (hosmc_plant.h) and the signal
 * source include it after defining their record.
 */
#ifndef HOSMC_PARAMETERS_MODEL_H
#define HOSMC_PARAMETERS_MODEL_H

#include <stdio.h>
#include <string.h>

#include "hosmc_model.h"

void hosmc_model_free(HosmcModel *m) { (void)m; }

void hosmc_model_retune(HosmcModel *m, const double *params) { memcpy(m->p, params, sizeof m->p); }

void hosmc_model_retune_refused(char *out, size_t size, const char *all, const HosmcProblem *first, double t) {
    (void)first;
    snprintf(out, size, "at t = %g s: %s", t, all);
}

int hosmc_model_check(const double *params, char *why, size_t size, HosmcProblem *first) {
    HosmcProblems pr = {why, size, 0, 0, first};
    why[0] = '\0';
    return hosmc_check_all(&pr, params);
}

#endif
