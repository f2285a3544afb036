/*
 * The FMI 2.0 co-simulation front, for either back end (hosmc_backend.h): the Python host of the pythonfmu
 * FMUs, or a native C model.
 *
 * This front owns what FMI 2.0 defines: the checks of fmi2Instantiate (name, fmuType, GUID, and for a back end
 * that reads resources the resource URI: RFC 8089's file:/p, file:///p, file://localhost/p, percent-decoded),
 * the allowed states of every call (FMI 2.0 section 4.2.4: one mask table, below; an error moves the instance
 * to Error), the typed value calls and the status queries.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "hosmc_backend.h"
#ifndef HOSMC_NO_RESOURCES
#include "hosmc_location.h"
#endif

/* the states in which each call is allowed (FMI 2.0, 4.2.4) */
#define ANY HOSMC_ALL_BUT_FATAL
#define MAY_GET (HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | HOSMC_TERMINATED | HOSMC_ERROR)
#define MAY_SET (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE)
#define MAY_STATUS (HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | HOSMC_TERMINATED)
static const struct {
    int setup, enter_init, exit_init, terminate, step;
} ALLOWED = {HOSMC_INSTANTIATED, HOSMC_INSTANTIATED, HOSMC_INITIALIZATION_MODE,
             HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED, HOSMC_STEP_COMPLETE};

static const char *state_name(int state) {
    switch (state) {
    case HOSMC_INSTANTIATED: return "Instantiated";
    case HOSMC_INITIALIZATION_MODE: return "Initialization Mode";
    case HOSMC_STEP_COMPLETE: return "Step Complete";
    case HOSMC_STEP_FAILED: return "Step Failed";
    case HOSMC_TERMINATED: return "Terminated";
    case HOSMC_ERROR: return "Error";
    case HOSMC_FATAL: return "Fatal";
    default: return "unknown";
    }
}

static const Front FMI2 = {2, "fmi2", "FMI 2.0, section 4.2.4",
                           "; after an error only fmi2Reset, fmi2SetFMUstate, fmi2Get* and fmi2FreeInstance are allowed",
                           HOSMC_ERROR, state_name};

/* ---- the FMI 2.0 API ---------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging_on) {
    char text[HOSMC_MESSAGE_SIZE + 512];
    const char *label = name ? name : HOSMC_MODEL_IDENTIFIER;
    Host host = {2, functions ? functions->componentEnvironment : NULL,
                 functions ? (Fmi2Logger)functions->logger : NULL, NULL};
#define REFUSE(...) do { snprintf(text, sizeof text, __VA_ARGS__); \
        hosmc_deliver(&host, label, ST_ERROR, "logStatusError", text, 1); return NULL; } while (0)
    if (!name || !*name) REFUSE("fmi2Instantiate: instanceName must be a non-empty string");
    if (type != fmi2CoSimulation)
        REFUSE("%s: fmi2Instantiate: this FMU supports co-simulation only, and fmuType %d (%s) was asked", label,
               (int)type, type == fmi2ModelExchange ? "Model Exchange" : "unknown");
    if (!guid || strcmp(guid, HOSMC_GUID) != 0)
        REFUSE("%s: fmi2Instantiate: GUID %s does not match this FMU's %s (FMI 2.0, 2.1.5: it must be identical)",
               label, guid ? guid : "(NULL)", HOSMC_GUID);
#ifdef HOSMC_NO_RESOURCES
    (void)location; /* a native FMU reads no resources */
    const char *folder = NULL;
#else
    char error[HOSMC_MESSAGE_SIZE], folder[4096];
    if (!hosmc_resource_folder(location, "fmuResourceLocation", folder, sizeof folder, error, sizeof error) ||
        !hosmc_backend_check_resources(folder, location, error, sizeof error))
        REFUSE("%s: fmi2Instantiate: %s", label, error);
#endif
#undef REFUSE
    return hosmc_open(&FMI2, &host, name, folder, visible, logging_on);
}

void fmi2FreeInstance(fmi2Component c) { hosmc_free(c, "fmi2FreeInstance"); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    return (fmi2Status)hosmc_set_debug_logging(c, "fmi2SetDebugLogging", on, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    return (fmi2Status)hosmc_setup(c, "fmi2SetupExperiment", ALLOWED.setup, tol_defined, tol, start, stop_defined,
                                   stop, 0);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return (fmi2Status)hosmc_transition(c, "fmi2EnterInitializationMode", ALLOWED.enter_init,
                                        BE_ENTER_INITIALIZATION, HOSMC_INITIALIZATION_MODE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return (fmi2Status)hosmc_transition(c, "fmi2ExitInitializationMode", ALLOWED.exit_init, BE_EXIT_INITIALIZATION,
                                        HOSMC_STEP_COMPLETE);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return (fmi2Status)hosmc_transition(c, "fmi2Terminate", ALLOWED.terminate, BE_TERMINATE, HOSMC_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)hosmc_reset(c, "fmi2Reset"); }

/* ---- values: kinds 0 Real, 1 Integer, 2 Boolean, 3 String ------------------------------------------ */

#define VALUE_FUNCTION(DIR, NAME, QUALIFIED_TYPE, KIND, CTYPE, MASK, CALL)                                       \
    fmi2Status fmi2##DIR##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n, QUALIFIED_TYPE v[]) {   \
        int refused;                                                                                             \
        Instance *inst = hosmc_enter(c, "fmi2" #DIR #NAME, MASK, &refused);                                      \
        if (!inst) return (fmi2Status)refused;                                                                   \
        if (n > 0 && (!vr || !v)) {                                                                              \
            hosmc_say(inst, ST_ERROR, "%s: fmi2" #DIR #NAME ": NULL value reference or value array", inst->name); \
            return fmi2Error;                                                                                    \
        }                                                                                                        \
        if (n == 0) return fmi2OK;                                                                               \
        return (fmi2Status)CALL(inst, KIND, CTYPE, vr, n, v);                                                    \
    }

VALUE_FUNCTION(Get, Real, fmi2Real, 0, C_DOUBLE, MAY_GET, hosmc_get_values)
VALUE_FUNCTION(Get, Integer, fmi2Integer, 1, C_INT32, MAY_GET, hosmc_get_values)
VALUE_FUNCTION(Get, Boolean, fmi2Boolean, 2, C_INT_BOOLEAN, MAY_GET, hosmc_get_values)
VALUE_FUNCTION(Get, String, fmi2String, 3, C_STRING, MAY_GET, hosmc_get_values)
VALUE_FUNCTION(Set, Real, const fmi2Real, 0, C_DOUBLE, MAY_SET, hosmc_set_values)
VALUE_FUNCTION(Set, Integer, const fmi2Integer, 1, C_INT32, MAY_SET, hosmc_set_values)
VALUE_FUNCTION(Set, Boolean, const fmi2Boolean, 2, C_INT_BOOLEAN, MAY_SET, hosmc_set_values)
VALUE_FUNCTION(Set, String, const fmi2String, 3, C_STRING, MAY_SET, hosmc_set_values)

/* ---- stepping ----------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    int refused;
    Instance *inst = hosmc_enter(c, "fmi2DoStep", ALLOWED.step, &refused);
    if (!inst) return (fmi2Status)refused;
    if (hosmc_check_step(inst, "fmi2DoStep", t, h) != ST_OK) return fmi2Error;
    int status = hosmc_step(inst, t, h);
    return (fmi2Status)hosmc_settle(inst, status, status == ST_DISCARD ? HOSMC_STEP_FAILED : HOSMC_STEP_COMPLETE);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = hosmc_lookup(c, "fmi2CancelStep");
    if (!inst) return fmi2Error;
    hosmc_say(inst, ST_ERROR, "%s: fmi2CancelStep: this FMU never returns fmi2Pending, so there is no step to cancel "
              "(state %s)", inst->name, state_name(inst->state));
    return fmi2Error;
}

/* A status this FMU does not define: an error naming the call (in a state where the call is allowed). */
static fmi2Status undefined_status(fmi2Component c, const char *function, int kind, const char *why) {
    int refused;
    Instance *inst = hosmc_enter(c, function, MAY_STATUS, &refused);
    if (!inst) return (fmi2Status)refused;
    hosmc_say(inst, ST_ERROR, "%s: %s(%d): %s", inst->name, function, kind, why);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)v;
    return undefined_status(c, "fmi2GetStatus", (int)k, "there is no asynchronous step (fmi2DoStepStatus needs "
                            "fmi2Pending)");
}

/* The instance for a status query that is allowed in its state and asks for the one kind defined, else NULL
 * with *status set (an error naming the kind that is defined). */
static Instance *status_query(fmi2Component c, const char *function, int kind, int defined, const char *name,
                              const void *value, int *status) {
    Instance *inst = hosmc_enter(c, function, MAY_STATUS, status);
    if (inst && (kind != defined || !value)) {
        hosmc_say(inst, ST_ERROR, "%s: %s: only %s is defined (with a non-NULL value pointer)", inst->name, function,
                  name);
        *status = fmi2Error;
        return NULL;
    }
    return inst;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    int refused;
    Instance *inst = status_query(c, "fmi2GetRealStatus", (int)k, fmi2LastSuccessfulTime, "fmi2LastSuccessfulTime",
                                  v, &refused);
    if (!inst) return (fmi2Status)refused;
    *v = inst->time_known ? inst->time : NAN;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)v;
    return undefined_status(c, "fmi2GetIntegerStatus", (int)k, "no integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    int refused;
    Instance *inst = status_query(c, "fmi2GetBooleanStatus", (int)k, fmi2Terminated, "fmi2Terminated", v, &refused);
    if (!inst) return (fmi2Status)refused;
    *v = fmi2False; /* the model never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)v;
    return undefined_status(c, "fmi2GetStringStatus", (int)k, "there is no pending status");
}

/* ---- FMU states (the core keeps them) ----------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    return (fmi2Status)hosmc_get_fmu_state(c, "fmi2GetFMUstate", s);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    return (fmi2Status)hosmc_set_fmu_state(c, "fmi2SetFMUstate", s);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    return (fmi2Status)hosmc_free_fmu_state(c, "fmi2FreeFMUstate", s);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    return (fmi2Status)hosmc_serialized_size(c, "fmi2SerializedFMUstateSize", s, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size) {
    return (fmi2Status)hosmc_serialize(c, "fmi2SerializeFMUstate", s, out, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *s) {
    return (fmi2Status)hosmc_deserialize(c, "fmi2DeSerializeFMUstate", in, size, s);
}

/* ---- what this FMU does not provide ------------------------------------------------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return (fmi2Status)hosmc_not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return (fmi2Status)hosmc_not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return (fmi2Status)hosmc_not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
