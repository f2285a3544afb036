/*
 * The native back end (fmu_common/binary/hosmc_backend.h): a C model (hosmc_model.h) behind the same FMI 2.0
 * and FMI 3.0 fronts as the Python FMUs, with its Python FMU's own interface (hosmc_vrs.h is generated from that
 * FMU's model description). Only libc and libm at run time; after initialization no allocation, file or lock
 * (FMU states excepted: they are made on request). Every refusal changes nothing (HOSMC_REFUSED), in the Python
 * FMU's words.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hosmc_backend.h"
#include "hosmc_model.h"

#define NP HOSMC_NPARAMS
#define NI (HOSMC_NINPUTS > 0 ? HOSMC_NINPUTS : 1)
#define NO (HOSMC_NOUTPUTS > 0 ? HOSMC_NOUTPUTS : 1)
#define NF (HOSMC_NFLAGS > 0 ? HOSMC_NFLAGS : 1)

typedef struct {
    double params[NP], pending[NP];
    unsigned char has_pending[NP];
    int any_pending; /* some has_pending is set: a step looks no further when it is not */
    double inputs[NI], outputs[NO];
    unsigned char flags[NF];
} Values;

struct Backend {
    Values v;
    HosmcModel *model; /* hosmc_model_size() bytes, made at instantiation */
    int model_ready;   /* initialized: its memory is held */
};

static void drop_model(Backend *be) {
    if (be->model_ready) hosmc_model_free(be->model);
    be->model_ready = 0;
    memset(be->model, 0, hosmc_model_size());
}

static void defaults(Backend *be) {
    memset(&be->v, 0, sizeof be->v);
    memcpy(be->v.params, hosmc_param_defaults, sizeof be->v.params);
    drop_model(be);
}

int hosmc_backend_alive(Instance *inst, const char *function) {
    (void)inst, (void)function;
    return 1;
}

int hosmc_backend_open(Instance *inst, const char *folder, int visible, char *why, size_t size) {
    (void)folder, (void)visible; /* a native FMU reads no resources and shows no window */
    Backend *be = (Backend *)calloc(1, sizeof(Backend));
    HosmcModel *model = (HosmcModel *)calloc(1, hosmc_model_size());
    if (!be || !model) {
        free(be);
        free(model);
        snprintf(why, size, "out of memory");
        return -1;
    }
    be->model = model;
    defaults(be);
    inst->backend = be;
    inst->extent = hosmc_vr_extent;
    inst->extent_count = HOSMC_NVRS;
    return 0;
}

void hosmc_backend_close(Instance *inst) {
    Backend *be = inst->backend;
    if (!be) return;
    drop_model(be);
    free(be->model);
    free(be);
    inst->backend = NULL;
}

/* ---- the state machine's events ----------------------------------------------------------------- */

int hosmc_backend_setup(Instance *inst, int tol_defined, double tol, double start, int stop_defined, double stop) {
    (void)inst, (void)tol_defined, (void)tol, (void)start, (void)stop_defined, (void)stop; /* the core keeps time */
    return ST_OK;
}

int hosmc_backend_event(Instance *inst, int event) {
    Backend *be = inst->backend;
    if (event != BE_EXIT_INITIALIZATION) return ST_OK;
    char why[HOSMC_WHY_SIZE * 4];
    if (hosmc_model_check(be->v.params, why, sizeof why, NULL) > 0 ||
        hosmc_model_init(be->model, be->v.params, inst->time_known ? inst->time : 0.0, be->v.outputs, be->v.flags, why,
                         sizeof why) != 0) {
        hosmc_say(inst, ST_ERROR, "%s: %s", inst->name, why);
        return ST_ERROR;
    }
    be->model_ready = 1;
    return ST_OK;
}

int hosmc_backend_reset(Instance *inst) {
    defaults(inst->backend);
    return ST_OK;
}

/* ---- values ------------------------------------------------------------------------------------- */

/* the fronts' kinds (FMI 2.0: 0 Real, 1 Integer, 2 Boolean, 3 String; FMI 3.0: 0 Float64, 1 Int32, 2 Boolean,
 * 3 String, 4 Int64) against hosmc_vrs.h's types (0 Real, 1 Integer, 2 Boolean, 3 String, 4 Enumeration) */
static const char *type_name(int version, int type) {
    static const char *const fmi2[] = {"Real", "Integer", "Boolean", "String", "Integer"};
    static const char *const fmi3[] = {"Float64", "Int32", "Boolean", "String", "Int64"};
    return (version == 3 ? fmi3 : fmi2)[type];
}

static int kind_fits(int version, int kind, int type) {
    if (version == 2 && kind == 1) return type == 1 || type == 4; /* FMI 2.0 moves an Enumeration as an Integer */
    return kind == type;
}

static const char *article(const char *word) { return strchr("AEIOU", word[0]) ? "an" : "a"; }

/* the call's name, for a refusal only (a call that is served formats nothing) */
static void function_name(const Instance *inst, int set, int kind, char *out, size_t size) {
    snprintf(out, size, "%s%s%s", inst->front->prefix, set ? "Set" : "Get", type_name(inst->front->version, kind));
}

static int variable_of(Instance *inst, int set, unsigned vr, int kind) {
    int version = inst->front->version;
    char function[32];
    if (vr >= HOSMC_NVRS || hosmc_vr_class[vr] == 0 || kind < 0 || kind > 4) {
        function_name(inst, set, kind < 0 || kind > 4 ? 0 : kind, function, sizeof function);
        hosmc_say(inst, ST_ERROR, "%s: %s: no variable has value reference %u", inst->name, function, vr);
        return -1;
    }
    int type = hosmc_vr_type[vr];
    if (!kind_fits(version, kind, type)) {
        function_name(inst, set, kind, function, sizeof function);
        const char *actual = type_name(version, type), *wanted = type_name(version, kind);
        char shown[64];
        if (version == 3 && type == 4) snprintf(shown, sizeof shown, "an Enumeration (Int64)");
        else snprintf(shown, sizeof shown, "%s %s variable", article(actual), actual);
        hosmc_say(inst, ST_ERROR, "%s: %s: %s (value reference %u) is %s, not %s %s: use %sGet%s/%sSet%s",
                  inst->name, function, hosmc_vr_names[vr], vr, shown, article(wanted), wanted,
                  inst->front->prefix, actual, inst->front->prefix, actual);
        return -1;
    }
    return 0;
}

static double read_value(const Backend *be, unsigned vr) {
    int index = hosmc_vr_index[vr];
    switch (hosmc_vr_class[vr]) {
    case VR_PARAM: return be->v.has_pending[index] ? be->v.pending[index] : be->v.params[index];
    case VR_INPUT: return be->v.inputs[index];
    case VR_OUTPUT: return be->v.outputs[index];
    default: return be->v.flags[index];
    }
}

int hosmc_backend_get(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values) {
    for (size_t i = 0; i < n; i++)
        if (variable_of(inst, 0, vr[i], kind)) return HOSMC_REFUSED;
    const Backend *be = inst->backend;
    for (size_t i = 0; i < n; i++) {
        double v = read_value(be, vr[i]);
        switch (ctype) {
        case C_DOUBLE: ((double *)values)[i] = v; break;
        case C_INT32: ((int32_t *)values)[i] = (int32_t)v; break;
        case C_INT64: ((int64_t *)values)[i] = (int64_t)v; break;
        case C_INT_BOOLEAN: ((int *)values)[i] = v != 0.0; break;
        case C_BOOL: ((unsigned char *)values)[i] = v != 0.0; break;
        default: return HOSMC_REFUSED; /* no String variables: variable_of said so */
        }
    }
    return ST_OK;
}

/* why a variable may not be set now (adapter.settable), or NULL */
static const char *settable(const Instance *inst, unsigned vr) {
    int cls = hosmc_vr_class[vr];
    if (cls == VR_INPUT) return NULL;
    if (inst->state & (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE))
        return cls == VR_PARAM ? NULL : "is an output: it cannot be set";
    if (cls == VR_PARAM && (hosmc_param_flags[hosmc_vr_index[vr]] & 4)) return NULL;
    if (cls == VR_PARAM)
        return inst->front->version == 3
                   ? "is a fixed parameter: it can only be set before fmi3ExitInitializationMode (FMI 3.0; only "
                     "tunable parameters and inputs may change while stepping)"
                   : "is a fixed parameter: it can only be set before fmi2ExitInitializationMode (FMI 2.0, 4.2.4; "
                     "only tunable parameters and inputs may change while stepping)";
    return "is an output: it cannot be set";
}

static double value_at(int ctype, const void *values, size_t i) {
    switch (ctype) {
    case C_DOUBLE: return ((const double *)values)[i];
    case C_INT32: return ((const int32_t *)values)[i];
    case C_INT64: return (double)((const int64_t *)values)[i];
    case C_INT_BOOLEAN: return ((const int *)values)[i] != 0;
    default: return ((const unsigned char *)values)[i] != 0;
    }
}

int hosmc_backend_set(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values) {
    Backend *be = inst->backend;
    char function[32];
    for (size_t i = 0; i < n; i++) { /* every value checked before any is stored: a refusal changes nothing */
        if (variable_of(inst, 1, vr[i], kind) || ctype == C_STRING) return HOSMC_REFUSED;
        const char *why = settable(inst, vr[i]);
        if (why) {
            function_name(inst, 1, kind, function, sizeof function);
            hosmc_say(inst, ST_ERROR, "%s: %s: %s (value reference %u) %s", inst->name, function, hosmc_vr_names[vr[i]],
                      vr[i], why);
            return HOSMC_REFUSED;
        }
        char own[HOSMC_WHY_SIZE * 2]; /* while stepping, a value's own problems refuse the call itself */
        if (hosmc_vr_class[vr[i]] == VR_PARAM && inst->state == HOSMC_STEP_COMPLETE &&
            hosmc_check_value(hosmc_vr_index[vr[i]], value_at(ctype, values, i), own, sizeof own) > 0) {
            function_name(inst, 1, kind, function, sizeof function);
            hosmc_say(inst, ST_ERROR, "%s: %s: %s (refused while stepping; previous values kept)", inst->name,
                      function, own);
            return HOSMC_REFUSED;
        }
    }
    for (size_t i = 0; i < n; i++) {
        double v = value_at(ctype, values, i);
        int index = hosmc_vr_index[vr[i]];
        if (hosmc_vr_class[vr[i]] != VR_PARAM) {
            be->v.inputs[index] = v;
        } else if (inst->state == HOSMC_STEP_COMPLETE) {
            be->v.pending[index] = v;
            be->v.has_pending[index] = 1;
            be->v.any_pending = 1;
        } else {
            be->v.params[index] = v;
            hosmc_model_flags(be->v.params, be->v.outputs, be->v.flags);
        }
    }
    return ST_OK;
}

/* ---- stepping ----------------------------------------------------------------------------------- */

int hosmc_backend_step(Instance *inst, double t, double h) {
    Backend *be = inst->backend;
    if (!be->model_ready) { /* a state taken before initialization was restored */
        hosmc_say(inst, ST_ERROR, "%s: doStep called before exitInitializationMode", inst->name);
        return ST_ERROR;
    }
    if (be->v.any_pending) { /* the tunable changes made while stepping, as a whole */
        double merged[NP];
        char why[HOSMC_WHY_SIZE * 4], text[HOSMC_WHY_SIZE * 5];
        memcpy(merged, be->v.params, sizeof merged);
        for (int i = 0; i < NP; i++)
            if (be->v.has_pending[i]) merged[i] = be->v.pending[i];
        memset(be->v.has_pending, 0, sizeof be->v.has_pending);
        be->v.any_pending = 0;
        HosmcProblem first;
        if (hosmc_model_check(merged, why, sizeof why, &first) > 0) {
            hosmc_model_retune_refused(text, sizeof text, why, &first, t);
            hosmc_say(inst, ST_ERROR, "%s: %s", inst->name, text);
            return ST_ERROR;
        }
        memcpy(be->v.params, merged, sizeof merged);
        hosmc_model_retune(be->model, merged);
    }
    char why[HOSMC_WHY_SIZE * 2];
    int done = hosmc_model_step(be->model, be->v.inputs, t, h, be->v.outputs, be->v.flags, why, sizeof why);
    if (done < 0) {
        hosmc_say(inst, ST_ERROR, "%s: %s", inst->name, why);
        return ST_ERROR;
    }
    if (done > 0) hosmc_say(inst, ST_WARNING, "%s: %s", inst->name, why); /* said, and the step is fmi2OK, as the
                                                                          Python FMU's */
    return ST_OK;
}

/* ---- FMU states: a fixed-size, versioned record, then the model's own bytes ---------------------- */

#define STATE_MAGIC 0x484f534dU /* "HOSM" */
#define STATE_VERSION 2U        /* 2: the front's time and machine state kept by the core, not here */

typedef struct {
    uint32_t magic, version, order, params;
    uint64_t size, extra;
    int32_t model_ready, reserved;
    Values v;
} StateHeader; /* then the model's states (hosmc_model_save), `extra` bytes */

typedef struct {
    size_t size;
    unsigned char data[];
} Snapshot;

static size_t state_size(uint64_t extra) { return sizeof(StateHeader) + (size_t)extra; }

static Snapshot *snapshot(size_t size) {
    Snapshot *s = (Snapshot *)malloc(sizeof(Snapshot) + size);
    if (s) s->size = size;
    return s;
}

int hosmc_backend_state_get(Instance *inst, void **object) {
    const Backend *be = inst->backend;
    uint64_t extra = be->model_ready ? hosmc_model_state_size(be->model) : 0;
    Snapshot *s = snapshot(state_size(extra));
    if (!s) {
        hosmc_say(inst, ST_ERROR, "%s: out of memory for an FMU state", inst->name);
        return ST_ERROR;
    }
    StateHeader head;
    memset(&head, 0, sizeof head);
    head.magic = STATE_MAGIC;
    head.version = STATE_VERSION;
    head.order = HOSMC_NINPUTS;
    head.params = NP;
    head.size = s->size;
    head.extra = extra;
    head.model_ready = be->model_ready;
    head.v = be->v;
    memcpy(s->data, &head, sizeof head);
    if (extra) hosmc_model_save(be->model, s->data + sizeof head);
    *object = s;
    return ST_OK;
}

/* why a record cannot be restored into this instance, or NULL */
static const char *refusal(const unsigned char *data, size_t size, StateHeader *head) {
    if (size < sizeof *head) return "shorter than its header";
    memcpy(head, data, sizeof *head);
    if (head->magic != STATE_MAGIC) return "not a state of this FMU (its mark is wrong)";
    if (head->version != STATE_VERSION) return "of another version of this FMU";
    if (head->order != HOSMC_NINPUTS || head->params != NP) return "of a build with other variables (another n)";
    if (head->size != size || head->size != state_size(head->extra)) return "truncated or padded";
    char why[HOSMC_WHY_SIZE * 4];
    if (head->model_ready && hosmc_model_check(head->v.params, why, sizeof why, NULL) > 0)
        return "holding refused parameters";
    return NULL;
}

int hosmc_backend_state_set(Instance *inst, void *object) {
    const Snapshot *s = (const Snapshot *)object;
    Backend *be = inst->backend;
    StateHeader head;
    const char *why = refusal(s->data, s->size, &head);
    if (why) {
        hosmc_say(inst, ST_ERROR, "%s: %sSetFMU%s: the state is %s; the instance is unchanged", inst->name,
                  inst->front->prefix, inst->front->version == 3 ? "State" : "state", why);
        return HOSMC_REFUSED;
    }
    if (head.model_ready) { /* the model made anew for the record's parameters, then its states read */
        HosmcModel *fresh = (HosmcModel *)calloc(1, hosmc_model_size());
        double outputs[NO];
        unsigned char flags[NF];
        char text[HOSMC_WHY_SIZE * 4];
        if (!fresh) {
            hosmc_say(inst, ST_ERROR, "%s: out of memory; the instance is unchanged", inst->name);
            return HOSMC_REFUSED;
        }
        if (hosmc_model_init(fresh, head.v.params, 0.0, outputs, flags, text, sizeof text) != 0 || /* outputs: the
                                                                                               record's */
            hosmc_model_state_size(fresh) != head.extra ||
            hosmc_model_load(fresh, s->data + sizeof head, (size_t)head.extra) != 0) {
            hosmc_model_free(fresh);
            free(fresh);
            hosmc_say(inst, ST_ERROR, "%s: the state does not fit its own parameters; the instance is unchanged",
                      inst->name);
            return HOSMC_REFUSED;
        }
        drop_model(be);
        free(be->model);
        be->model = fresh;
        be->model_ready = 1;
    } else {
        drop_model(be);
    }
    be->v = head.v;
    return ST_OK;
}

void hosmc_backend_state_free(Instance *inst, void *object) {
    (void)inst;
    free(object);
}

int hosmc_backend_state_bytes(Instance *inst, void *object, unsigned char **data, size_t *size) {
    const Snapshot *s = (const Snapshot *)object;
    *data = (unsigned char *)malloc(s->size);
    if (!*data) {
        hosmc_say(inst, ST_ERROR, "%s: out of memory for a serialized FMU state", inst->name);
        return ST_ERROR;
    }
    memcpy(*data, s->data, s->size);
    *size = s->size;
    return ST_OK;
}

int hosmc_backend_state_load(Instance *inst, const unsigned char *data, size_t size, void **object) {
    StateHeader head;
    const char *why = refusal(data, size, &head);
    if (why) {
        hosmc_say(inst, ST_ERROR, "%s: %sDeSerializeFMUstate: serialized state refused (it is %s); the slave is "
                  "unchanged", inst->name, inst->front->prefix, why);
        return HOSMC_REFUSED;
    }
    Snapshot *s = snapshot(size);
    if (!s) return ST_ERROR;
    memcpy(s->data, data, size);
    *object = s;
    return ST_OK;
}
