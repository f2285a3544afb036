/*
 * What the FMI fronts (fmi2_front.c, fmi3_front.c) share with the instance core (hosmc_instances.c), whichever
 * back end computes the model: the Python host that drives a pythonfmu slave (python_backend.c) or a native C
 * model (fmu_common/native/native_backend.c). As the Reference FMUs' fronts serve every model.c, a front owns
 * what its standard defines (the signatures, the checks of its instantiation, the allowed states of each call
 * in one mask table, the names in its messages: a Front); the core owns the live instances, the messages, the
 * state machine's mechanics and the FMU states' bookkeeping; a back end owns the numbers (hosmc_backend.h).
 *
 * Portable C99 (the native FMUs are compiled by importers for their targets): no POSIX, no lock, no Python.
 */
#ifndef HOSMC_FRONT_H
#define HOSMC_FRONT_H

#include <stddef.h>

#include "hosmc_binding.h" /* the states (bits) and HOSMC_REFUSED */

#ifndef HOSMC_MODEL_IDENTIFIER /* the Python FMUs' build defines it; a native FMU's sources say it */
#include "hosmc_vrs.h"
#endif

#if defined(__GNUC__) || defined(__clang__)
#define HOSMC_PRINTF(f, a) __attribute__((format(printf, f, a)))
#else
#define HOSMC_PRINTF(f, a)
#endif

/* Statuses: FMI 2.0 and FMI 3.0 number them alike (fmi2OK == fmi3OK == 0, ..., fatal == 4). */
enum { ST_OK, ST_WARNING, ST_DISCARD, ST_ERROR, ST_FATAL };

#define HOSMC_MESSAGE_SIZE 8192
#define HOSMC_ALL_BUT_FATAL (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE | \
                             HOSMC_STEP_FAILED | HOSMC_TERMINATED | HOSMC_ERROR)

/* What a front's standard defines, for the core's messages and state changes. */
typedef struct Front {
    int version;             /* 2 or 3 */
    const char *prefix;      /* "fmi2", "fmi3": the functions' names in messages */
    const char *rules;       /* where the state machine is defined, for refusals */
    const char *after_error; /* what may be called after an error */
    int error_state;         /* where an fmiError leaves the instance (FMI 2.0 Error, FMI 3.0 Terminated) */
    const char *(*state_name)(int state);
} Front;

/* The host's logger: FMI 2.0 fmi2CallbackLogger (a format string, with the instance name), or FMI 3.0
 * fmi3LogMessageCallback (a plain message). */
typedef void (*Fmi2Logger)(void *environment, const char *instance, int status, const char *category,
                           const char *format, ...);
typedef void (*Fmi3Logger)(void *environment, int status, const char *category, const char *message);
typedef struct Host {
    int version;
    void *environment;
    Fmi2Logger logger2;
    Fmi3Logger logger3;
} Host;

typedef struct Backend Backend; /* each back end's own, per instance */
typedef struct FmuState FmuState;

typedef struct Instance {
    const Front *front;
    char name[256];
    Host host;
    int logging_on;
    int state;
    double time;          /* the end of the last step, or the start time */
    int time_known;       /* after a deserialized state, the time is not known */
    const unsigned *extent; /* FMI 3.0: values per value reference (1 a scalar, k an array's head, 0 none) */
    size_t extent_count;
    FmuState *states;
    Backend *backend;
} Instance;

struct FmuState {
    FmuState *next; /* the instance's states: a pointer that is none of them is refused, never followed */
    Instance *owner;
    void *object;          /* the back end's */
    double time;
    int time_known;
    int machine_state;     /* the instance's state when it was taken (0: unknown, a deserialized state) */
};

/* How values cross the C API */
enum { C_DOUBLE, C_INT32, C_INT64, C_INT_BOOLEAN, C_BOOL, C_STRING };

/* messages: to the host's logger (errors and warnings always), or stderr without one */
void hosmc_deliver(const Host *host, const char *name, int status, const char *category, const char *text,
                   int logging_on);
void hosmc_say(Instance *inst, int status, const char *format, ...) HOSMC_PRINTF(3, 4);

/* instances: open (NULL after a message through `host`), find, enter a call, settle its status, free */
Instance *hosmc_open(const Front *front, const Host *host, const char *name, const char *folder, int visible,
                     int logging_on);
Instance *hosmc_lookup(void *c, const char *function);
Instance *hosmc_enter(void *c, const char *function, int allowed, int *status);
int hosmc_settle(Instance *inst, int status, int next_state);
void hosmc_enter_error_state(void *c, int status); /* a live instance to the front's error state (or Fatal) */
void hosmc_free(void *c, const char *function);

/* calls whose whole body both fronts share; each returns the status to give the host */
int hosmc_setup(void *c, const char *function, int allowed, int tol_defined, double tol, double start,
                int stop_defined, double stop, int next_state); /* FMI 2.0 setup, FMI 3.0 enter init */
int hosmc_transition(void *c, const char *function, int allowed, int event, int next_state);
int hosmc_reset(void *c, const char *function);
int hosmc_set_debug_logging(void *c, const char *function, int on, size_t n, const char *const categories[]);
int hosmc_get_values(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values);
int hosmc_set_values(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values);
int hosmc_check_step(Instance *inst, const char *function, double t, double h); /* ST_OK or ST_ERROR */
int hosmc_step(Instance *inst, double t, double h);
int hosmc_get_fmu_state(void *c, const char *function, void **s);
int hosmc_set_fmu_state(void *c, const char *function, void *s);
int hosmc_free_fmu_state(void *c, const char *function, void **s);
int hosmc_serialized_size(void *c, const char *function, void *s, size_t *size);
int hosmc_serialize(void *c, const char *function, void *s, void *out, size_t size);
int hosmc_deserialize(void *c, const char *function, const void *in, size_t size, void **s);
int hosmc_not_provided(void *c, const char *function, const char *why);

#endif
