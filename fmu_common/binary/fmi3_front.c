/*
 * The FMI 3.0 co-simulation front, for either back end (hosmc_backend.h), over the instance core
 * (hosmc_instances.c), as the FMI 2.0 front: the Python host of the pythonfmu FMUs, or a native C model.
 *
 * What differs from FMI 2.0, and is decided here:
 *   - resourcePath is an absolute path (FMI 3.0, 2.3.1), taken as it is; a file URI is read as the FMI 2.0
 *     front reads it (a native model reads no resources, and ignores it). The instantiationToken must equal
 *     the model description's.
 *   - The states are Instantiated, Initialization Mode, Step Mode and Terminated: there is no Event Mode
 *     (hasEventMode = false; eventModeUsed = true is refused at instantiation, as the Reference FMUs do) and no
 *     Configuration Mode (no structural parameters). Every fmi3Error, a refused argument or call included,
 *     moves the instance to Terminated (2.3.1; `finish`), from where fmi3Get*, fmi3Reset, the FMU-state
 *     functions and fmi3FreeInstance remain; a restored FMU state brings back the state machine's state it
 *     was taken in.
 *   - fmi3DoStep answers its flags: no event, no termination request, no early return, and lastSuccessfulTime
 *     the time reached (the step's start when it was refused). fmi3Discard leaves the instance in Step Mode
 *     ("in the same state as before the call").
 *   - Arrays: the back end tells how many values each value reference moves (fmu_common/arrays.py: the adapter,
 *     or the native FMU's generated table); a call is expanded into the elements' value references, and
 *     nValues must be their number.
 *   - An Enumeration moves with fmi3Get/SetInt64, Integers with fmi3Get/SetInt32; fmi3Boolean is a C bool.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "hosmc_backend.h"
#ifndef HOSMC_NO_RESOURCES
#include "hosmc_location.h"
#endif

#ifndef HOSMC_TIME_VR
#error "define HOSMC_TIME_VR: the value reference of the independent variable time (fmi3_description.py)"
#endif

/* the states in which each call is allowed (FMI 3.0, 4.2): one table */
#define STEP_MODE HOSMC_STEP_COMPLETE /* the core's Step Complete is FMI 3.0's Step Mode */
#define MAY_GET (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | STEP_MODE | HOSMC_TERMINATED)
#define MAY_SET (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | STEP_MODE)
static const struct {
    int enter_init, exit_init, terminate, step;
} ALLOWED = {HOSMC_INSTANTIATED, HOSMC_INITIALIZATION_MODE, STEP_MODE, STEP_MODE};

static const char *state_name(int state) {
    switch (state) {
    case HOSMC_INSTANTIATED: return "Instantiated";
    case HOSMC_INITIALIZATION_MODE: return "Initialization Mode";
    case STEP_MODE: return "Step Mode";
    case HOSMC_TERMINATED: return "Terminated";
    case HOSMC_FATAL: return "Fatal";
    default: return "unknown";
    }
}

static const Front FMI3 = {3, "fmi3", "FMI 3.0, sections 2.3 and 4.2",
                           "; in Terminated (where an fmi3Error also leads) only fmi3Get*, fmi3Reset, the FMU-state "
                           "functions and fmi3FreeInstance are allowed",
                           HOSMC_TERMINATED, state_name};

/* Every fmi3Error leads to Terminated, and fmi3Fatal to Fatal: "If any function called in super state FMU
 * State Settable returns fmi3Error, the FMU enters state Terminated" (FMI 3.0, 2.3.1), a refused argument
 * or an out-of-state call included (2.2.4: those must return fmi3Error), as the Reference FMUs do. From
 * Terminated, an FMU state restored or fmi3Reset goes on. */
static fmi3Status finish(fmi3Instance c, int status) {
    if (status >= ST_ERROR) hosmc_enter_error_state(c, status);
    return (fmi3Status)status;
}

/* ---- instances ---------------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String categories[]) {
    return finish(c, hosmc_set_debug_logging(c, "fmi3SetDebugLogging", on, n, categories));
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resource_path,
                                         fmi3Boolean visible, fmi3Boolean logging_on, fmi3Boolean event_mode_used,
                                         fmi3Boolean early_return_allowed, const fmi3ValueReference required[],
                                         size_t n_required, fmi3InstanceEnvironment environment,
                                         fmi3LogMessageCallback log_message,
                                         fmi3IntermediateUpdateCallback intermediate_update) {
    (void)early_return_allowed, (void)required, (void)intermediate_update; /* never returns early */
    char text[HOSMC_MESSAGE_SIZE + 512];
    const char *label = name ? name : HOSMC_MODEL_IDENTIFIER;
    Host host = {3, environment, NULL, (Fmi3Logger)log_message};
#define REFUSE(...) do { snprintf(text, sizeof text, __VA_ARGS__); \
        hosmc_deliver(&host, label, ST_ERROR, "logStatusError", text, 1); return NULL; } while (0)
    if (!name || !*name) REFUSE("fmi3InstantiateCoSimulation: instanceName must be a non-empty string");
    if (!token || strcmp(token, HOSMC_GUID) != 0)
        REFUSE("%s: fmi3InstantiateCoSimulation: instantiationToken %s does not match this FMU's %s (FMI 3.0, "
               "2.3.1: it must be passed unchanged)", label, token ? token : "(NULL)", HOSMC_GUID);
    if (event_mode_used)
        REFUSE("%s: fmi3InstantiateCoSimulation: this FMU has no Event Mode (hasEventMode = false): instantiate it "
               "with eventModeUsed = false", label);
    if (n_required > 0)
        REFUSE("%s: fmi3InstantiateCoSimulation: %zu requiredIntermediateVariables were asked, but this FMU has no "
               "intermediate update (providesIntermediateUpdate = false)", label, n_required);
#ifdef HOSMC_NO_RESOURCES
    (void)resource_path; /* a native FMU reads no resources */
    const char *folder = NULL;
#else
    char error[HOSMC_MESSAGE_SIZE], folder[4096];
    if (!resource_path)
        REFUSE("%s: fmi3InstantiateCoSimulation: resourcePath is NULL, and this FMU cannot work without its "
               "resources folder (the slave's Python lives there)", label);
    if (!hosmc_resource_folder(resource_path, "resourcePath", folder, sizeof folder, error, sizeof error) ||
        !hosmc_backend_check_resources(folder, resource_path, error, sizeof error))
        REFUSE("%s: fmi3InstantiateCoSimulation: %s", label, error);
#endif
#undef REFUSE
    return hosmc_open(&FMI3, &host, name, folder, visible, logging_on);
}

/* The other interface types: refused with a message (the model description lists co-simulation only). */
static fmi3Instance other_interface(fmi3String name, fmi3InstanceEnvironment environment,
                                    fmi3LogMessageCallback log_message, const char *function) {
    Host host = {3, environment, NULL, (Fmi3Logger)log_message};
    char text[512];
    snprintf(text, sizeof text, "%s: %s: this FMU supports co-simulation only (fmi3InstantiateCoSimulation)",
             name ? name : HOSMC_MODEL_IDENTIFIER, function);
    hosmc_deliver(&host, name, ST_ERROR, "logStatusError", text, 1);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resource_path,
                                          fmi3Boolean visible, fmi3Boolean logging_on,
                                          fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message) {
    (void)token, (void)resource_path, (void)visible, (void)logging_on;
    return other_interface(name, environment, log_message, "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resource_path,
                                               fmi3Boolean visible, fmi3Boolean logging_on,
                                               fmi3InstanceEnvironment environment,
                                               fmi3LogMessageCallback log_message, fmi3ClockUpdateCallback clock_update,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)token, (void)resource_path, (void)visible, (void)logging_on, (void)clock_update, (void)lock, (void)unlock;
    return other_interface(name, environment, log_message, "fmi3InstantiateScheduledExecution");
}

void fmi3FreeInstance(fmi3Instance c) { hosmc_free(c, "fmi3FreeInstance"); }

/* ---- the state machine's calls ------------------------------------------------------------------ */

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tol_defined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stop_defined, fmi3Float64 stop) {
    return finish(c, hosmc_setup(c, "fmi3EnterInitializationMode", ALLOWED.enter_init, tol_defined, tol, start,
                                 stop_defined, stop, HOSMC_INITIALIZATION_MODE));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    return finish(c, hosmc_transition(c, "fmi3ExitInitializationMode", ALLOWED.exit_init, BE_EXIT_INITIALIZATION,
                                      STEP_MODE));
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    return finish(c, hosmc_transition(c, "fmi3Terminate", ALLOWED.terminate, BE_TERMINATE, HOSMC_TERMINATED));
}

fmi3Status fmi3Reset(fmi3Instance c) { return finish(c, hosmc_reset(c, "fmi3Reset")); }

/* A call this FMU does not provide (a mode, a capability): the core's refusal naming why, then Terminated. */
static fmi3Status unsupported(fmi3Instance c, const char *function, const char *why) {
    return finish(c, hosmc_not_provided(c, function, why));
}

#define NO_EVENT_MODE "this FMU has no Event Mode (hasEventMode = false)"
#define NO_CONFIGURATION "this FMU has no structural parameters, so no Configuration Mode"
#define MODEL_EXCHANGE_ONLY "a Model Exchange function, and this FMU is co-simulation only"
#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3EnterEventMode(fmi3Instance c) { return unsupported(c, "fmi3EnterEventMode", NO_EVENT_MODE); }
fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterStepMode", "Step Mode is entered by fmi3ExitInitializationMode; "
                       NO_EVENT_MODE);
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates", NO_EVENT_MODE);
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *update_needed, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_defined, fmi3Float64 *next_time) {
    (void)update_needed, (void)terminate, (void)nominals_changed, (void)values_changed, (void)next_defined,
        (void)next_time;
    return unsupported(c, "fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode", NO_CONFIGURATION);
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode", NO_CONFIGURATION);
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterContinuousTimeMode", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_prior, fmi3Boolean *enter_event,
                                       fmi3Boolean *terminate) {
    (void)no_prior, (void)enter_event, (void)terminate;
    return unsupported(c, "fmi3CompletedIntegratorStep", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    return unsupported(c, "fmi3SetTime", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    (void)x, (void)n;
    return unsupported(c, "fmi3SetContinuousStates", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 d[], size_t n) {
    (void)d, (void)n;
    return unsupported(c, "fmi3GetContinuousStateDerivatives", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n) {
    (void)z, (void)n;
    return unsupported(c, "fmi3GetEventIndicators", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    (void)x, (void)n;
    return unsupported(c, "fmi3GetContinuousStates", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t n) {
    (void)nominals, (void)n;
    return unsupported(c, "fmi3GetNominalsOfContinuousStates", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)n;
    return unsupported(c, "fmi3GetNumberOfEventIndicators", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)n;
    return unsupported(c, "fmi3GetNumberOfContinuousStates", MODEL_EXCHANGE_ONLY);
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 time) {
    (void)clock, (void)time;
    return unsupported(c, "fmi3ActivateModelPartition", "a Scheduled Execution function, and this FMU is "
                       "co-simulation only");
}

/* ---- values ------------------------------------------------------------------------------------- */

/* The pythonfmu value references behind an FMI 3.0 call, each array expanded into its elements; their number,
 * or -1 after a message. *out is `vr` itself (only scalars), `local`, or malloc'd (the caller frees it). */
static long expand(Instance *inst, const char *function, const fmi3ValueReference vr[], size_t nvr, size_t nvalues,
                   unsigned *local, size_t local_size, unsigned **out) {
    size_t total = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= inst->extent_count || inst->extent[vr[i]] == 0) {
            hosmc_say(inst, ST_ERROR, "%s: %s: no variable has value reference %u", inst->name, function,
                      (unsigned)vr[i]);
            return -1;
        }
        total += inst->extent[vr[i]];
    }
    if (total != nvalues) {
        hosmc_say(inst, ST_ERROR, "%s: %s: nValues is %zu, but the %zu value references hold %zu values (an array moves "
            "all its elements)", inst->name, function, nvalues, nvr, total);
        return -1;
    }
    if (total == nvr) {
        *out = (unsigned *)vr;
        return (long)total;
    }
    unsigned *expanded = total <= local_size ? local : (unsigned *)malloc(total * sizeof(unsigned));
    if (!expanded) {
        hosmc_say(inst, ST_ERROR, "%s: %s: out of memory", inst->name, function);
        return -1;
    }
    size_t j = 0;
    for (size_t i = 0; i < nvr; i++)
        for (unsigned k = 0; k < inst->extent[vr[i]]; k++) expanded[j++] = vr[i] + k;
    *out = expanded;
    return (long)total;
}

static fmi3Status values(fmi3Instance c, const char *function, int set, int kind, int ctype,
                         const fmi3ValueReference vr[], size_t nvr, const void *in, void *out, size_t nvalues);

/* A call that names the independent variable `time`: its value is the instance's time (the start time, then
 * the end of the last step); it cannot be set (FMI 3.0, 2.4.7.4). The rest is asked one value reference at a
 * time. */
static fmi3Status with_time(Instance *inst, fmi3Instance c, const char *function, int set, int kind, int ctype,
                            const fmi3ValueReference vr[], size_t nvr, void *out, size_t nvalues) {
    if (set || ctype != C_DOUBLE) {
        hosmc_say(inst, ST_ERROR, "%s: %s: time (value reference %u) is the independent variable: it is read with "
            "fmi3GetFloat64 and never set", inst->name, function, (unsigned)HOSMC_TIME_VR);
        return finish(c, fmi3Error);
    }
    size_t total = 0; /* every count first: nothing is written unless the host's array holds them all */
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != HOSMC_TIME_VR && (vr[i] >= inst->extent_count || inst->extent[vr[i]] == 0))
            return values(c, function, 0, kind, ctype, &vr[i], 1, NULL, out, 0); /* says which */
        total += vr[i] == HOSMC_TIME_VR ? 1 : inst->extent[vr[i]];
    }
    if (total != nvalues) {
        hosmc_say(inst, ST_ERROR, "%s: %s: nValues is %zu, but the %zu value references name %zu values (time counts "
            "one); nothing was written", inst->name, function, nvalues, nvr, total);
        return finish(c, fmi3Error);
    }
    size_t at = 0;
    for (size_t i = 0; i < nvr; i++) {
        size_t count = vr[i] == HOSMC_TIME_VR ? 1 : inst->extent[vr[i]];
        if (vr[i] == HOSMC_TIME_VR) {
            ((double *)out)[at] = inst->time;
        } else {
            fmi3Status status = values(c, function, 0, kind, ctype, &vr[i], 1, NULL, (double *)out + at, count);
            if (status > fmi3Warning) return status;
        }
        at += count;
    }
    return fmi3OK;
}

/* One typed get or set: the state allowed, the arrays expanded, then the back end (KINDS3 numbers `kind`:
 * 0 Float64, 1 Int32, 2 Boolean, 3 String, 4 Int64). */
static fmi3Status values(fmi3Instance c, const char *function, int set, int kind, int ctype,
                         const fmi3ValueReference vr[], size_t nvr, const void *in, void *out, size_t nvalues) {
    int refused;
    Instance *inst = hosmc_enter(c, function, set ? MAY_SET : MAY_GET, &refused);
    if (!inst) return finish(c, refused);
    if (nvr > 0 && (!vr || !(set ? in : out))) {
        hosmc_say(inst, ST_ERROR, "%s: %s: NULL value reference or value array", inst->name, function);
        return finish(c, fmi3Error);
    }
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] == HOSMC_TIME_VR)
            return with_time(inst, c, function, set, kind, ctype, vr, nvr, out, nvalues);
    unsigned local[64], *vrs = NULL;
    long n = expand(inst, function, vr, nvr, nvalues, local, sizeof local / sizeof *local, &vrs);
    if (n < 0) return finish(c, fmi3Error);
    if (n == 0) return fmi3OK;
    int status = set ? hosmc_set_values(inst, kind, ctype, vrs, (size_t)n, in)
                     : hosmc_get_values(inst, kind, ctype, vrs, (size_t)n, out);
    if (vrs != local && vrs != (unsigned *)vr) free(vrs);
    return finish(c, status);
}

#define GETTER(NAME, TYPE, KIND, CTYPE)                                                                        \
    fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, TYPE v[], size_t nv) { \
        return values(c, "fmi3Get" #NAME, 0, KIND, CTYPE, vr, nvr, NULL, v, nv);                              \
    }
#define SETTER(NAME, TYPE, KIND, CTYPE)                                                                        \
    fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const TYPE v[],        \
                             size_t nv) {                                                                      \
        return values(c, "fmi3Set" #NAME, 1, KIND, CTYPE, vr, nvr, v, NULL, nv);                              \
    }

GETTER(Float64, fmi3Float64, 0, C_DOUBLE)
SETTER(Float64, fmi3Float64, 0, C_DOUBLE)
GETTER(Int32, fmi3Int32, 1, C_INT32)
SETTER(Int32, fmi3Int32, 1, C_INT32)
GETTER(Int64, fmi3Int64, 4, C_INT64)
SETTER(Int64, fmi3Int64, 4, C_INT64)
GETTER(Boolean, fmi3Boolean, 2, C_BOOL)
SETTER(Boolean, fmi3Boolean, 2, C_BOOL)
GETTER(String, fmi3String, 3, C_STRING)
SETTER(String, fmi3String, 3, C_STRING)

/* The types this FMU has no variable of: any value reference is refused by name (the state checked first). */
static fmi3Status none_of(fmi3Instance c, const char *function, int set, const char *type,
                          const fmi3ValueReference vr[], size_t nvr) {
    int refused;
    Instance *inst = hosmc_enter(c, function, set ? MAY_SET : MAY_GET, &refused);
    if (!inst) return finish(c, refused);
    if (nvr == 0) return fmi3OK;
    hosmc_say(inst, ST_ERROR, "%s: %s: value reference %u is not a %s variable: this FMU has no %s variables", inst->name,
        function, vr ? (unsigned)vr[0] : 0u, type, type);
    return finish(c, fmi3Error);
}

#define NONE_OF(NAME, TYPE)                                                                                    \
    fmi3Status fmi3Get##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, TYPE v[], size_t nv) { \
        (void)v, (void)nv;                                                                                     \
        return none_of(c, "fmi3Get" #NAME, 0, #NAME, vr, nvr);                                                 \
    }                                                                                                          \
    fmi3Status fmi3Set##NAME(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const TYPE v[],        \
                             size_t nv) {                                                                      \
        (void)v, (void)nv;                                                                                     \
        return none_of(c, "fmi3Set" #NAME, 1, #NAME, vr, nvr);                                                 \
    }

NONE_OF(Float32, fmi3Float32)
NONE_OF(Int8, fmi3Int8)
NONE_OF(UInt8, fmi3UInt8)
NONE_OF(Int16, fmi3Int16)
NONE_OF(UInt16, fmi3UInt16)
NONE_OF(UInt32, fmi3UInt32)
NONE_OF(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[], fmi3Binary v[],
                         size_t nv) {
    (void)sizes, (void)v, (void)nv;
    return none_of(c, "fmi3GetBinary", 0, "Binary", vr, nvr);
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary v[], size_t nv) {
    (void)sizes, (void)v, (void)nv;
    return none_of(c, "fmi3SetBinary", 1, "Binary", vr, nvr);
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[]) {
    (void)v;
    return none_of(c, "fmi3GetClock", 0, "Clock", vr, nvr);
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[]) {
    (void)v;
    return none_of(c, "fmi3SetClock", 1, "Clock", vr, nvr);
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[],
                                  fmi3IntervalQualifier q[]) {
    (void)vr, (void)nvr, (void)v, (void)q;
    return unsupported(c, "fmi3GetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier q[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)q;
    return unsupported(c, "fmi3GetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[]) {
    (void)vr, (void)nvr, (void)v;
    return unsupported(c, "fmi3GetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(c, "fmi3GetShiftFraction", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[]) {
    (void)vr, (void)nvr, (void)v;
    return unsupported(c, "fmi3SetIntervalDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(c, "fmi3SetIntervalFraction", NO_CLOCKS);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[]) {
    (void)vr, (void)nvr, (void)v;
    return unsupported(c, "fmi3SetShiftDecimal", NO_CLOCKS);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return unsupported(c, "fmi3SetShiftFraction", NO_CLOCKS);
}

/* ---- stepping ----------------------------------------------------------------------------------- */

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior, fmi3Boolean *event_needed,
                      fmi3Boolean *terminate, fmi3Boolean *early_return, fmi3Float64 *last_successful_time) {
    (void)no_prior;
    int refused;
    Instance *inst = hosmc_enter(c, "fmi3DoStep", ALLOWED.step, &refused);
    if (!inst) return finish(c, refused);
    if (!event_needed || !terminate || !early_return || !last_successful_time) {
        hosmc_say(inst, ST_ERROR, "%s: fmi3DoStep: NULL pointer for eventHandlingNeeded, terminateSimulation, "
                  "earlyReturn or lastSuccessfulTime (all four are outputs)", inst->name);
        return finish(c, fmi3Error);
    }
    *event_needed = fmi3False;
    *terminate = fmi3False;
    *early_return = fmi3False;
    *last_successful_time = t;
    if (hosmc_check_step(inst, "fmi3DoStep", t, h) != ST_OK) return finish(c, fmi3Error);
    int status = hosmc_step(inst, t, h);
    if (status <= ST_WARNING) *last_successful_time = inst->time;
    return finish(c, hosmc_settle(inst, status, STEP_MODE)); /* fmi3Discard: still in Step Mode, as before */
}

/* ---- FMU states (the core keeps them) ----------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) {
    return finish(c, hosmc_get_fmu_state(c, "fmi3GetFMUState", s));
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    return finish(c, hosmc_set_fmu_state(c, "fmi3SetFMUState", s));
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    return finish(c, hosmc_free_fmu_state(c, "fmi3FreeFMUState", s));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size) {
    return finish(c, hosmc_serialized_size(c, "fmi3SerializedFMUStateSize", s, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte out[], size_t size) {
    return finish(c, hosmc_serialize(c, "fmi3SerializeFMUState", s, out, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte in[], size_t size, fmi3FMUState *s) {
    return finish(c, hosmc_deserialize(c, "fmi3DeserializeFMUState", in, size, s));
}

/* ---- what this FMU does not provide ------------------------------------------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t n_unknowns,
                                        const fmi3ValueReference knowns[], size_t n_knowns, const fmi3Float64 seed[],
                                        size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns, (void)n_unknowns, (void)knowns, (void)n_knowns, (void)seed, (void)n_seed, (void)sensitivity,
        (void)n_sensitivity;
    return unsupported(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t n_unknowns,
                                    const fmi3ValueReference knowns[], size_t n_knowns, const fmi3Float64 seed[],
                                    size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity) {
    (void)unknowns, (void)n_unknowns, (void)knowns, (void)n_knowns, (void)seed, (void)n_seed, (void)sensitivity,
        (void)n_sensitivity;
    return unsupported(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 v[], size_t nv) {
    (void)vr, (void)nvr, (void)orders, (void)v, (void)nv;
    return unsupported(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr, (void)n;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies",
                       "providesPerElementDependencies is false; the ModelStructure lists them");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent, size_t element_dependent[],
                                       fmi3ValueReference independents[], size_t element_independents[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent, (void)element_dependent, (void)independents, (void)element_independents, (void)kinds, (void)n;
    return unsupported(c, "fmi3GetVariableDependencies",
                       "providesPerElementDependencies is false; the ModelStructure lists them");
}
