/*
 * The interface of a back end: what the instance core (hosmc_instances.c) asks of the model behind the fronts.
 * Two implement it: the Python host (python_backend.c: a pythonfmu slave through fmu_common/adapter.py) and the
 * native models (fmu_common/native/native_backend.c over hosmc_model.h). An FMU's binary links one of them.
 *
 * Every function takes a live instance in a state its call allows (the core checked) and returns a status:
 * ST_OK .. ST_FATAL, or HOSMC_REFUSED (fmi*Error to the host, the instance's state unchanged). Messages go
 * through hosmc_say. A back end that takes a lock (the Python one takes the GIL) takes and releases it inside.
 */
#ifndef HOSMC_BACKEND_H
#define HOSMC_BACKEND_H

#include "hosmc_front.h"

/* the back end's events, in the state machine's order */
enum { BE_ENTER_INITIALIZATION, BE_EXIT_INITIALIZATION, BE_TERMINATE };

/* 1 when it can serve a call now; else 0 after a message (the Python interpreter finalized by the host) */
int hosmc_backend_alive(Instance *inst, const char *function);
/* make the instance's back end (inst->backend; for FMI 3.0 inst->extent too) from the resources `folder` (NULL
 * when the FMU has none); 0, or -1 with the reason in why */
int hosmc_backend_open(Instance *inst, const char *folder, int visible, char *why, size_t size);
void hosmc_backend_close(Instance *inst); /* never fails; frees what open made */
#ifndef HOSMC_NO_RESOURCES
/* the back end reads resources: 1 when `folder` (from the host's `location`) holds what it needs, else 0 with a
 * reason (a native model defines HOSMC_NO_RESOURCES, and the fronts do not read the location at all) */
int hosmc_backend_check_resources(const char *folder, const char *location, char *why, size_t size);
#endif

int hosmc_backend_setup(Instance *inst, int tol_defined, double tol, double start, int stop_defined, double stop);
int hosmc_backend_event(Instance *inst, int event);
int hosmc_backend_reset(Instance *inst);

/* values: `kind` as the front numbers its types (FMI 2.0: 0 Real, 1 Integer, 2 Boolean, 3 String; FMI 3.0 adds
 * 4 Int64, the Enumerations), `ctype` how they are laid out (C_*), value references expanded (no arrays) */
int hosmc_backend_get(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values);
int hosmc_backend_set(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values);

/* one step from t over h > 0 (checked by the core) */
int hosmc_backend_step(Instance *inst, double t, double h);

/* FMU states: an object of the back end's own, made, restored, freed, serialized (into malloc'd bytes the caller
 * frees) and made again from such bytes (checked: a crafted or truncated state is refused, nothing changed) */
int hosmc_backend_state_get(Instance *inst, void **object);
int hosmc_backend_state_set(Instance *inst, void *object);
void hosmc_backend_state_free(Instance *inst, void *object);
int hosmc_backend_state_bytes(Instance *inst, void *object, unsigned char **data, size_t *size);
int hosmc_backend_state_load(Instance *inst, const unsigned char *data, size_t size, void **object);

#endif
