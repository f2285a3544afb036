/*
 * The native FMUs' FMI 2.0 co-simulation front, one for every model (hosmc_model.h): a model behind its
 * Python FMU's own interface (the same variables and value references: hosmc_vrs.h is generated from that
 * FMU's model description). Only libc and libm at run time; no allocation, file or lock in fmi2DoStep.
 *
 * The state machine is FMI 2.0's (section 4.2.4): a call outside its states is refused with fmi2Error and
 * changes nothing; an error in fmi2DoStep or fmi2ExitInitializationMode moves the instance to Error, from
 * which fmi2Reset, fmi2SetFMUstate, fmi2Get* and fmi2FreeInstance are allowed.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "hosmc_model.h"

#define NP HOSMC_NPARAMS
#define NI (HOSMC_NINPUTS > 0 ? HOSMC_NINPUTS : 1)
#define NO (HOSMC_NOUTPUTS > 0 ? HOSMC_NOUTPUTS : 1)
#define NF (HOSMC_NFLAGS > 0 ? HOSMC_NFLAGS : 1)

enum { S_INSTANTIATED = 1, S_INIT = 2, S_STEP = 4, S_FAILED = 8, S_TERMINATED = 16, S_ERROR = 32 };
#define MAY_GET (S_INIT | S_STEP | S_FAILED | S_TERMINATED | S_ERROR)
#define MAY_SET (S_INSTANTIATED | S_INIT | S_STEP)
#define ANY (S_INSTANTIATED | S_INIT | S_STEP | S_FAILED | S_TERMINATED | S_ERROR)

typedef struct {
    double params[NP], pending[NP];
    unsigned char has_pending[NP];
    int any_pending; /* some has_pending is set: doStep looks no further when it is not */
    double inputs[NI], outputs[NO];
    unsigned char flags[NF];
    int time_known;
    double time; /* the end of the last step, or the start time */
} Values;

typedef struct {
    char name[256];
    fmi2CallbackFunctions cb;
    int logging_on, state;
    Values v;
    HosmcModel *model; /* hosmc_model_size() bytes, made at instantiation */
    int model_ready;   /* initialized: its memory is held */
    char failure[HOSMC_WHY_SIZE * 4];
} Instance;

static const char *state_name(int state) {
    switch (state) {
    case S_INSTANTIATED: return "Instantiated";
    case S_INIT: return "Initialization Mode";
    case S_STEP: return "Step Complete";
    case S_FAILED: return "Step Failed";
    case S_TERMINATED: return "Terminated";
    case S_ERROR: return "Error";
    default: return "unknown";
    }
}

static void say(Instance *inst, fmi2Status status, const char *format, ...) __attribute__((format(printf, 3, 4)));
static void say(Instance *inst, fmi2Status status, const char *format, ...) {
    if (!inst->logging_on && status < fmi2Warning) return; /* errors and warnings always */
    char text[HOSMC_WHY_SIZE * 8], escaped[2 * sizeof text];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    static const char *const categories[] = {"logAll", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                             "logStatusFatal"};
    if (!inst->cb.logger) {
        if (status >= fmi2Error) fprintf(stderr, "%s (%s): %s\n", inst->name, categories[status], text);
        return;
    }
    size_t j = 0; /* the text is the format: a host that formats it prints it, one that does not reads it */
    for (size_t i = 0; text[i]; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    inst->cb.logger(inst->cb.componentEnvironment, inst->name, status, categories[status], escaped);
}

/* The live instances: a call with a pointer that is not one (freed, never made) is refused, not followed.
 * Slots are taken and cleared with atomic operations, and looked up without a lock (constant work). */
#define MAX_INSTANCES 1024
static void *volatile live[MAX_INSTANCES];

#if defined(_MSC_VER)
#include <windows.h>
#define TAKE(slot, value) (InterlockedCompareExchangePointer((PVOID volatile *)(slot), (value), NULL) == NULL)
#define CLEAR(slot) InterlockedExchangePointer((PVOID volatile *)(slot), NULL)
#define READ(slot) (*(slot))
#else
#define TAKE(slot, value) __atomic_compare_exchange_n((slot), &(void *){NULL}, (value), 0, __ATOMIC_SEQ_CST, \
                                                      __ATOMIC_SEQ_CST)
#define CLEAR(slot) __atomic_store_n((slot), NULL, __ATOMIC_SEQ_CST)
#define READ(slot) __atomic_load_n((slot), __ATOMIC_SEQ_CST)
#endif

static int add_live(void *inst) {
    for (int i = 0; i < MAX_INSTANCES; i++)
        if (TAKE(&live[i], inst)) return 1;
    return 0;
}

static int remove_live(void *inst) {
    for (int i = 0; i < MAX_INSTANCES; i++)
        if (READ(&live[i]) == inst) {
            CLEAR(&live[i]);
            return 1;
        }
    return 0;
}

static Instance *lookup(fmi2Component c, const char *function) {
    for (int i = 0; c && i < MAX_INSTANCES; i++)
        if (READ(&live[i]) == c) return c;
    fprintf(stderr, "%s: %s called with %s, not a live instance of this FMU (freed, or never instantiated)\n",
            HOSMC_MODEL_IDENTIFIER, function, c ? "a component pointer" : "a NULL component");
    return NULL;
}

/* the instance, if the call is allowed in its state; else NULL after a message */
static Instance *enter(fmi2Component c, const char *function, int allowed) {
    Instance *inst = lookup(c, function);
    if (!inst) return NULL;
    if (!(inst->state & allowed)) {
        say(inst, fmi2Error, "%s: %s is not allowed in state %s (FMI 2.0, section 4.2.4)%s", inst->name, function,
            state_name(inst->state),
            inst->state == S_ERROR ? "; after an error only fmi2Reset, fmi2SetFMUstate, fmi2Get* and "
                                     "fmi2FreeInstance are allowed" : "");
        return NULL;
    }
    return inst;
}

static fmi2Status fail(Instance *inst, int next_state, const char *format, ...) __attribute__((format(printf, 3, 4)));
static fmi2Status fail(Instance *inst, int next_state, const char *format, ...) {
    char text[HOSMC_WHY_SIZE * 6];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    say(inst, fmi2Error, "%s: %s", inst->name, text);
    if (next_state) inst->state = next_state;
    return fmi2Error;
}

static void drop_model(Instance *inst) {
    if (inst->model_ready) hosmc_model_free(inst->model);
    inst->model_ready = 0;
    memset(inst->model, 0, hosmc_model_size());
}

static void defaults(Instance *inst) {
    memset(&inst->v, 0, sizeof inst->v);
    memcpy(inst->v.params, hosmc_param_defaults, sizeof inst->v.params);
    drop_model(inst);
    inst->failure[0] = '\0';
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging_on) {
    (void)location; /* a native FMU reads no resources */
    (void)visible;
    const char *label = name && *name ? name : HOSMC_MODEL_IDENTIFIER;
    Instance probe;
    memset(&probe, 0, sizeof probe);
    snprintf(probe.name, sizeof probe.name, "%s", label);
    if (functions) probe.cb = *functions;
#define REFUSE(...) do { say(&probe, fmi2Error, __VA_ARGS__); return NULL; } while (0)
    if (!name || !*name) REFUSE("fmi2Instantiate: instanceName must be a non-empty string");
    if (type != fmi2CoSimulation)
        REFUSE("%s: fmi2Instantiate: this FMU supports co-simulation only, and fmuType %d (%s) was asked", label,
               (int)type, type == fmi2ModelExchange ? "Model Exchange" : "unknown");
    if (!guid || strcmp(guid, HOSMC_GUID) != 0)
        REFUSE("%s: fmi2Instantiate: GUID %s does not match this FMU's %s (FMI 2.0, 2.1.5: it must be identical)",
               label, guid ? guid : "(NULL)", HOSMC_GUID);
    Instance *inst = calloc(1, sizeof *inst);
    HosmcModel *model = calloc(1, hosmc_model_size());
    if (!inst || !model) {
        free(inst);
        free(model);
        return NULL;
    }
    memcpy(inst, &probe, sizeof probe);
    inst->model = model;
    if (!add_live(inst)) {
        free(inst->model);
        free(inst);
        REFUSE("%s: fmi2Instantiate: %d instances of this FMU are alive already, the most it keeps", label,
               MAX_INSTANCES);
    }
#undef REFUSE
    inst->logging_on = logging_on;
    inst->state = S_INSTANTIATED;
    defaults(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = lookup(c, "fmi2FreeInstance");
    if (!inst || !remove_live(inst)) return;
    drop_model(inst);
    free(inst->model);
    free(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)n;
    (void)categories;
    Instance *inst = enter(c, "fmi2SetDebugLogging", ANY);
    if (!inst) return fmi2Error;
    inst->logging_on = on;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    Instance *inst = enter(c, "fmi2SetupExperiment", S_INSTANTIATED);
    if (!inst) return fmi2Error;
    if (!isfinite(start) || (stop_defined && !(stop >= start)) || (tol_defined && !(tol > 0.0)))
        return fail(inst, 0, "fmi2SetupExperiment: refused: startTime %g must be finite, stopTime %g (if defined) "
                    "at least startTime, tolerance %g (if defined) positive", start, stop, tol);
    inst->v.time = start;
    inst->v.time_known = 1;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = enter(c, "fmi2EnterInitializationMode", S_INSTANTIATED);
    if (!inst) return fmi2Error;
    inst->state = S_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = enter(c, "fmi2ExitInitializationMode", S_INIT);
    if (!inst) return fmi2Error;
    char why[HOSMC_WHY_SIZE * 4];
    if (hosmc_model_check(inst->v.params, why, sizeof why, NULL) > 0 ||
        hosmc_model_init(inst->model, inst->v.params, inst->v.outputs, inst->v.flags, why, sizeof why) != 0) {
        snprintf(inst->failure, sizeof inst->failure, "%s", why);
        return fail(inst, S_ERROR, "%s", why);
    }
    inst->model_ready = 1;
    inst->state = S_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = enter(c, "fmi2Terminate", S_STEP | S_FAILED);
    if (!inst) return fmi2Error;
    inst->state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = enter(c, "fmi2Reset", ANY);
    if (!inst) return fmi2Error;
    defaults(inst);
    inst->state = S_INSTANTIATED;
    return fmi2OK;
}

/* ---- values ----------------------------------------------------------------------------------------- */

static int variable_of(Instance *inst, const char *function, fmi2ValueReference vr, int type) {
    if (vr >= HOSMC_NVRS || hosmc_vr_class[vr] == 0) {
        fail(inst, 0, "%s: no variable has value reference %u", function, vr);
        return -1;
    }
    if (hosmc_vr_type[vr] != type) {
        static const char *const names[] = {"Real", "Integer", "Boolean", "String"};
        fail(inst, 0, "%s: %s (value reference %u) is %s %s variable, not %s %s: use fmi2Get%s/fmi2Set%s", function,
             hosmc_vr_names[vr], vr, hosmc_vr_type[vr] == 1 ? "an" : "a", names[hosmc_vr_type[vr]],
             type == 1 ? "an" : "a", names[type], names[hosmc_vr_type[vr]], names[hosmc_vr_type[vr]]);
        return -1;
    }
    return 0;
}

static double read_value(const Instance *inst, fmi2ValueReference vr) {
    int index = hosmc_vr_index[vr];
    switch (hosmc_vr_class[vr]) {
    case VR_PARAM: return inst->v.has_pending[index] ? inst->v.pending[index] : inst->v.params[index];
    case VR_INPUT: return inst->v.inputs[index];
    case VR_OUTPUT: return inst->v.outputs[index];
    default: return inst->v.flags[index];
    }
}

static fmi2Status get_values(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, void *values) {
    Instance *inst = enter(c, function, MAY_GET);
    if (!inst) return fmi2Error;
    if (n && (!vr || !values)) return fail(inst, 0, "%s: vr or value is NULL for %zu values", function, n);
    for (size_t i = 0; i < n; i++)
        if (variable_of(inst, function, vr[i], type)) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        double v = read_value(inst, vr[i]);
        if (type == 0) ((fmi2Real *)values)[i] = v;
        else if (type == 1) ((fmi2Integer *)values)[i] = (fmi2Integer)v;
        else ((fmi2Boolean *)values)[i] = v != 0.0;
    }
    return fmi2OK;
}

/* why a variable may not be set now (adapter.settable), or NULL */
static const char *settable(const Instance *inst, fmi2ValueReference vr) {
    int cls = hosmc_vr_class[vr];
    if (cls == VR_INPUT) return NULL;
    if (inst->state & (S_INSTANTIATED | S_INIT)) return cls == VR_PARAM ? NULL : "is an output: it cannot be set";
    if (cls == VR_PARAM && (hosmc_param_flags[hosmc_vr_index[vr]] & 4)) return NULL;
    if (cls == VR_PARAM)
        return "is a fixed parameter: it can only be set before fmi2ExitInitializationMode (FMI 2.0, 4.2.4; only "
               "tunable parameters and inputs may change while stepping)";
    return "is an output: it cannot be set";
}

static fmi2Status set_values(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                             size_t n, const void *values) {
    Instance *inst = enter(c, function, MAY_SET);
    if (!inst) return fmi2Error;
    if (n && (!vr || !values)) return fail(inst, 0, "%s: vr or value is NULL for %zu values", function, n);
    for (size_t i = 0; i < n; i++) { /* every value checked before any is stored: a refusal changes nothing */
        if (variable_of(inst, function, vr[i], type)) return fmi2Error;
        const char *why = settable(inst, vr[i]);
        if (why) return fail(inst, 0, "%s: %s (value reference %u) %s", function, hosmc_vr_names[vr[i]], vr[i], why);
        double v = type == 0 ? ((const fmi2Real *)values)[i] : type == 1 ? ((const fmi2Integer *)values)[i]
                                                                          : ((const fmi2Boolean *)values)[i] != 0;
        int index = hosmc_vr_index[vr[i]];
        char own[HOSMC_WHY_SIZE * 2]; /* while stepping, a value's own problems refuse the call itself */
        if (hosmc_vr_class[vr[i]] == VR_PARAM && inst->state == S_STEP &&
            hosmc_check_value(index, v, own, sizeof own) > 0)
            return fail(inst, 0, "%s: %s (refused while stepping; previous values kept)", function, own);
    }
    for (size_t i = 0; i < n; i++) {
        double v = type == 0 ? ((const fmi2Real *)values)[i] : type == 1 ? ((const fmi2Integer *)values)[i]
                                                                          : ((const fmi2Boolean *)values)[i] != 0;
        int index = hosmc_vr_index[vr[i]];
        switch (hosmc_vr_class[vr[i]]) {
        case VR_PARAM:
            if (inst->state == S_STEP) {
                inst->v.pending[index] = v;
                inst->v.has_pending[index] = 1;
                inst->v.any_pending = 1;
            } else {
                inst->v.params[index] = v;
                hosmc_model_flags(inst->v.params, inst->v.outputs, inst->v.flags);
            }
            break;
        default: inst->v.inputs[index] = v; break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", 0, vr, n, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", 1, vr, n, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", 2, vr, n, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)value;
    Instance *inst = enter(c, "fmi2GetString", MAY_GET);
    if (!inst) return fmi2Error;
    return n ? (variable_of(inst, "fmi2GetString", vr[0], 3), fmi2Error) : fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", 0, vr, n, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", 1, vr, n, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", 2, vr, n, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)value;
    Instance *inst = enter(c, "fmi2SetString", MAY_SET);
    if (!inst) return fmi2Error;
    return n ? (variable_of(inst, "fmi2SetString", vr[0], 3), fmi2Error) : fmi2OK;
}

/* ---- stepping ----------------------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    Instance *inst = enter(c, "fmi2DoStep", S_STEP);
    if (!inst) return fmi2Error;
    /* refusals that change nothing: the instance stays in Step Complete */
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return fail(inst, 0, "fmi2DoStep refused: currentCommunicationPoint %.17g must be finite and "
                    "communicationStepSize %.17g finite and positive", t, h);
    if (inst->v.time_known && t < inst->v.time - 1e-9 * fmax(1.0, fabs(inst->v.time)))
        return fail(inst, 0, "fmi2DoStep refused: currentCommunicationPoint %.17g s is before the end of the last "
                    "step, %.17g s (restore an FMU state to go back in time)", t, inst->v.time);
    if (!inst->model_ready) /* a state taken before initialization was restored */
        return fail(inst, S_ERROR, "doStep called before exitInitializationMode");
    if (inst->v.any_pending) { /* the tunable changes made while stepping, as a whole */
        double merged[NP];
        char why[HOSMC_WHY_SIZE * 4], text[HOSMC_WHY_SIZE * 5];
        memcpy(merged, inst->v.params, sizeof merged);
        for (int i = 0; i < NP; i++)
            if (inst->v.has_pending[i]) merged[i] = inst->v.pending[i];
        memset(inst->v.has_pending, 0, sizeof inst->v.has_pending);
        inst->v.any_pending = 0;
        HosmcProblem first;
        if (hosmc_model_check(merged, why, sizeof why, &first) > 0) {
            hosmc_model_retune_refused(text, sizeof text, why, &first, t);
            return fail(inst, S_ERROR, "%s", text);
        }
        memcpy(inst->v.params, merged, sizeof merged);
        hosmc_model_retune(inst->model, merged);
    }
    char why[HOSMC_WHY_SIZE * 2];
    int done = hosmc_model_step(inst->model, inst->v.inputs, t, h, inst->v.outputs, inst->v.flags, why, sizeof why);
    if (done < 0) return fail(inst, S_ERROR, "%s", why);
    if (done > 0) say(inst, fmi2Warning, "%s: %s", inst->name, why);
    inst->v.time = t + h;
    inst->v.time_known = 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = lookup(c, "fmi2CancelStep");
    if (!inst) return fmi2Error;
    say(inst, fmi2Error, "%s: fmi2CancelStep: this FMU never returns fmi2Pending, so there is no step to cancel "
        "(state %s)", inst->name, state_name(inst->state));
    return fmi2Error;
}

#define MAY_STATUS (S_STEP | S_FAILED | S_TERMINATED)

static fmi2Status undefined_status(fmi2Component c, const char *function, int kind, const char *why) {
    Instance *inst = enter(c, function, MAY_STATUS);
    if (!inst) return fmi2Error;
    say(inst, fmi2Error, "%s: %s(%d): %s", inst->name, function, kind, why);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)value;
    return undefined_status(c, "fmi2GetStatus", (int)s, "there is no asynchronous step (fmi2DoStepStatus needs "
                            "fmi2Pending)");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = enter(c, "fmi2GetRealStatus", MAY_STATUS);
    if (!inst) return fmi2Error;
    if (s != fmi2LastSuccessfulTime || !value) {
        say(inst, fmi2Error, "%s: fmi2GetRealStatus: only fmi2LastSuccessfulTime is defined (with a non-NULL value "
            "pointer)", inst->name);
        return fmi2Error;
    }
    *value = inst->v.time_known ? inst->v.time : NAN;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    return undefined_status(c, "fmi2GetIntegerStatus", (int)s, "no integer status is defined");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *inst = enter(c, "fmi2GetBooleanStatus", MAY_STATUS);
    if (!inst) return fmi2Error;
    if (s != fmi2Terminated || !value) {
        say(inst, fmi2Error, "%s: fmi2GetBooleanStatus: only fmi2Terminated is defined (with a non-NULL value "
            "pointer)", inst->name);
        return fmi2Error;
    }
    *value = fmi2False; /* the controller never asks to end the simulation */
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    return undefined_status(c, "fmi2GetStringStatus", (int)s, "there is no pending status");
}

static fmi2Status not_provided(fmi2Component c, const char *function, const char *why) {
    Instance *inst = enter(c, function, ANY);
    if (!inst) return fmi2Error;
    say(inst, fmi2Error, "%s: %s is not provided by this FMU (%s)", inst->name, function, why);
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value;
    return not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

/* ---- FMU state: a fixed-size, versioned record (the weights after it, 2 m doubles) ------------------- */

#define STATE_MAGIC 0x484f534dU /* "HOSM" */
#define STATE_VERSION 1U

typedef struct {
    uint32_t magic, version, order, params;
    uint64_t size, extra;
    int32_t machine_state, model_ready;
    Values v;
    char failure[HOSMC_WHY_SIZE * 4];
} StateHeader; /* then the model's states (hosmc_model_save), `extra` bytes */

static size_t state_size(uint64_t extra) { return sizeof(StateHeader) + extra; }

static void take(const Instance *inst, unsigned char *into) {
    StateHeader head;
    memset(&head, 0, sizeof head);
    uint64_t extra = inst->model_ready ? hosmc_model_state_size(inst->model) : 0;
    head.magic = STATE_MAGIC;
    head.version = STATE_VERSION;
    head.order = HOSMC_NINPUTS;
    head.params = NP;
    head.size = state_size(extra);
    head.extra = extra;
    head.machine_state = inst->state;
    head.model_ready = inst->model_ready;
    head.v = inst->v;
    memcpy(head.failure, inst->failure, sizeof head.failure);
    memcpy(into, &head, sizeof head);
    if (extra) hosmc_model_save(inst->model, into + sizeof head);
}

/* why a record cannot be restored into this instance, or NULL */
static const char *refusal(const Instance *inst, const unsigned char *data, size_t size, StateHeader *head) {
    if (size < sizeof *head) return "shorter than its header";
    memcpy(head, data, sizeof *head);
    if (head->magic != STATE_MAGIC) return "not a state of this FMU (its mark is wrong)";
    if (head->version != STATE_VERSION) return "of another version of this FMU";
    if (head->order != HOSMC_NINPUTS || head->params != NP) return "of a build with other variables (another n)";
    if (head->size != size || head->size != state_size(head->extra)) return "truncated or padded";
    if (head->machine_state & ~ANY || !head->machine_state) return "in no state of the FMI 2.0 state machine";
    char why[HOSMC_WHY_SIZE * 4];
    if (head->model_ready && hosmc_model_check(head->v.params, why, sizeof why, NULL) > 0)
        return "holding refused parameters";
    return NULL;
}

/* FMI 2.0: a restore brings an instance in Error or Step Failed back to Step Complete; any other state stays
 * (as the Python FMU's front does). A deserialized state does not know its time: the next step may start
 * anywhere. */
static fmi2Status restore(Instance *inst, const unsigned char *data, size_t size, const char *function,
                          int deserialized) {
    StateHeader head;
    const char *why = refusal(inst, data, size, &head);
    if (why) return fail(inst, 0, "%s: the state is %s; the instance is unchanged", function, why);
    if (head.model_ready) { /* the model made anew for the record's parameters, then its states read */
        HosmcModel *fresh = calloc(1, hosmc_model_size());
        double outputs[NO];
        unsigned char flags[NF];
        char text[HOSMC_WHY_SIZE * 4];
        if (!fresh) return fail(inst, 0, "%s: out of memory; the instance is unchanged", function);
        if (hosmc_model_init(fresh, head.v.params, outputs, flags, text, sizeof text) != 0 ||
            hosmc_model_state_size(fresh) != head.extra ||
            hosmc_model_load(fresh, data + sizeof head, (size_t)head.extra) != 0) {
            hosmc_model_free(fresh);
            free(fresh);
            return fail(inst, 0, "%s: the state does not fit its own parameters; the instance is unchanged",
                        function);
        }
        drop_model(inst);
        free(inst->model);
        inst->model = fresh;
        inst->model_ready = 1;
    } else {
        drop_model(inst);
    }
    inst->v = head.v;
    memcpy(inst->failure, head.failure, sizeof inst->failure);
    inst->failure[sizeof inst->failure - 1] = '\0';
    if (inst->state == S_ERROR || inst->state == S_FAILED) inst->state = S_STEP;
    if (deserialized) inst->v.time_known = 0;
    return fmi2OK;
}

typedef struct Snapshot {
    struct Snapshot *self; /* its own address: a pointer that is not a snapshot of this FMU is refused */
    const Instance *owner;
    int deserialized;
    size_t size;
    unsigned char data[];
} Snapshot;

/* the snapshot `s` if it is one of this instance's, else NULL after a message */
static Snapshot *own_state(Instance *inst, void *s, const char *function) {
    Snapshot *snap = s;
    if (!snap || snap->self != snap || snap->owner != inst) {
        say(inst, fmi2Error, "%s: %s: %s", inst->name, function,
            snap ? "the FMU state was not made by this instance (or was freed)" : "NULL state pointer");
        return NULL;
    }
    return snap;
}

static Snapshot *new_snapshot(Instance *inst, size_t size) {
    Snapshot *snap = malloc(sizeof *snap + size);
    if (snap) {
        snap->self = snap;
        snap->owner = inst;
        snap->deserialized = 0;
        snap->size = size;
    }
    return snap;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *inst = enter(c, "fmi2GetFMUstate", ANY);
    if (!inst) return fmi2Error;
    if (!s) return fail(inst, 0, "fmi2GetFMUstate: NULL state pointer");
    Snapshot *snap = NULL;
    if (*s && !(snap = own_state(inst, *s, "fmi2GetFMUstate"))) return fmi2Error;
    size_t size = state_size(inst->model_ready ? hosmc_model_state_size(inst->model) : 0);
    if (snap && snap->size != size) { /* the standard: a given state is overwritten; one of another size remade */
        snap->self = NULL;
        free(snap);
        snap = NULL;
    }
    if (!snap && !(snap = new_snapshot(inst, size))) return fail(inst, 0, "fmi2GetFMUstate: out of memory");
    take(inst, snap->data);
    *s = snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Instance *inst = enter(c, "fmi2SetFMUstate", ANY);
    if (!inst) return fmi2Error;
    Snapshot *snap = own_state(inst, s, "fmi2SetFMUstate");
    if (!snap) return fmi2Error;
    return restore(inst, snap->data, snap->size, "fmi2SetFMUstate", snap->deserialized);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *inst = enter(c, "fmi2FreeFMUstate", ANY);
    if (!inst) return fmi2Error;
    if (!s || !*s) return fmi2OK; /* freeing NULL is allowed */
    Snapshot *snap = own_state(inst, *s, "fmi2FreeFMUstate");
    if (!snap) return fmi2Error;
    snap->self = NULL;
    free(snap);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    Instance *inst = enter(c, "fmi2SerializedFMUstateSize", ANY);
    if (!inst) return fmi2Error;
    Snapshot *snap = own_state(inst, s, "fmi2SerializedFMUstateSize");
    if (!snap) return fmi2Error;
    if (!size) return fail(inst, 0, "fmi2SerializedFMUstateSize: NULL size pointer");
    *size = snap->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size) {
    Instance *inst = enter(c, "fmi2SerializeFMUstate", ANY);
    if (!inst) return fmi2Error;
    Snapshot *snap = own_state(inst, s, "fmi2SerializeFMUstate");
    if (!snap) return fmi2Error;
    if (!out)
        return fail(inst, 0, "fmi2SerializeFMUstate: the buffer is NULL (a buffer of the %zu bytes the serialized "
                    "size said is needed); nothing was written", snap->size);
    if (size != snap->size)
        return fail(inst, 0, "fmi2SerializeFMUstate: the buffer given is %zu bytes and the serialized state is %zu "
                    "bytes: they must be equal (ask for the serialized size first; the state may have changed "
                    "since); nothing was written", size, snap->size);
    memcpy(out, snap->data, snap->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *s) {
    Instance *inst = enter(c, "fmi2DeSerializeFMUstate", ANY);
    if (!inst) return fmi2Error;
    if (!in || !s || size == 0)
        return fail(inst, 0, "fmi2DeSerializeFMUstate: refused a state of %zu bytes (with non-NULL pointers); the "
                    "slave is unchanged", size);
    StateHeader head;
    const char *why = refusal(inst, (const unsigned char *)in, size, &head);
    if (why) return fail(inst, 0, "fmi2DeSerializeFMUstate: serialized state refused (it is %s); the slave is "
                         "unchanged", why);
    Snapshot *snap = new_snapshot(inst, size);
    if (!snap) return fail(inst, 0, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(snap->data, in, size);
    snap->deserialized = 1;
    *s = snap;
    return fmi2OK;
}
