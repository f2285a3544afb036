/*
 * The one interface between the native back end (native_backend.c, under the FMI 2.0 and 3.0 fronts of
 * fmu_common/binary/) and a model: the controller (fmu_src/native/controller_model.c), the cart-pole
 * (plant_fmu/native/), the Duffing oscillator (duffing_fmu/native/), the signal source (signal_fmu/native/). As
 * the Reference FMUs' fronts serve every model.c, the fronts and the back end own the state machine, the
 * instances, the values by value reference and the FMU states; a model owns its numbers and the words of its
 * own refusals (the Python slave's words, which the back-to-back tests compare).
 *
 * Values cross as flat arrays in the generated tables' order: parameters (hosmc_params.h), inputs, Real
 * outputs and Boolean outputs ("flags") in the order of the Python FMU's model description (hosmc_vrs.h).
 */
#ifndef HOSMC_MODEL_H
#define HOSMC_MODEL_H

#include <stddef.h>

#include "hosmc_params.h"
#include "hosmc_text.h"
#include "hosmc_vrs.h"

typedef struct HosmcModel HosmcModel; /* each model's own, hosmc_model_size() bytes, zeroed before init */

size_t hosmc_model_size(void);
/* every problem of a parameter set, "; "-joined in why (first: the first one's parts; may be NULL) */
int hosmc_model_check(const double *params, char *why, size_t size, HosmcProblem *first);
/* at fmi2ExitInitializationMode, with checked parameters: the model's memory (all it will use) and its
 * outputs at the start time start_s; 0, or -1 with the reason in why */
int hosmc_model_init(HosmcModel *m, const double *params, double start_s, double *outputs, unsigned char *flags,
                     char *why, size_t size);
void hosmc_model_free(HosmcModel *m);
/* tunable parameters changed while stepping, checked as a whole: applied (the states kept) */
void hosmc_model_retune(HosmcModel *m, const double *params);
/* the message of a refused retune at time t (all: every problem; first: the first one's parts) */
void hosmc_model_retune_refused(char *out, size_t size, const char *all, const HosmcProblem *first, double t);
/* one communication step from t over h > 0 with the inputs held: 0 (outputs and flags written), 1 (the same,
 * and a warning in why), or -1 (refused: nothing changed, the reason in why) */
int hosmc_model_step(HosmcModel *m, const double *inputs, double t, double h, double *outputs,
                     unsigned char *flags, char *why, size_t size);
/* the Boolean outputs that follow the parameters as soon as they are set (a plant's `fallen`) */
void hosmc_model_flags(const double *params, const double *outputs, unsigned char *flags);
/* the model's states for an FMU state: their size in bytes after init, written and read back (after init
 * with the record's parameters); load returns 0, or -1 when the bytes are not the model's */
size_t hosmc_model_state_size(const HosmcModel *m);
void hosmc_model_save(const HosmcModel *m, unsigned char *out);
int hosmc_model_load(HosmcModel *m, const unsigned char *in, size_t size);

#endif
