/*
 * The instance core under both FMI fronts, for either back end (hosmc_front.h says who owns what):
 *   - the live instances: a fixed table of slots taken and cleared with atomic operations and read without a
 *     lock (constant work, no lock in any call: what a real-time target asks), so that a freed or foreign
 *     pointer is refused, never followed; freed instances stay allocated a while (a quarantine), so that a
 *     stale pointer never names a new instance;
 *   - messages to the host's logger;
 *   - the state machine's mechanics: a call in a state where it is not allowed answers an error naming the call
 *     and the state; an error from the back end moves the instance to the front's error state, HOSMC_REFUSED
 *     leaves it where it was;
 *   - the bodies both fronts share, and the FMU states' bookkeeping (which instance made which state, the time
 *     and machine state it holds); the back end keeps what a state holds of the model.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hosmc_backend.h"

/* ---- messages ----------------------------------------------------------------------------------- */

static const char *category_of(int status) {
    switch (status) {
    case ST_WARNING: return "logStatusWarning";
    case ST_DISCARD: return "logStatusDiscard";
    case ST_ERROR: return "logStatusError";
    case ST_FATAL: return "logStatusFatal";
    default: return "logAll";
    }
}

/* To the host's logger; errors and warnings always (FMI 3.0, 2.2.4: error logging is on whatever the settings).
 * The FMI 2.0 logger takes a format string: every '%' of the text is doubled, so no host formats our text. */
void hosmc_deliver(const Host *host, const char *name, int status, const char *category, const char *text,
                   int logging_on) {
    if (!logging_on && status < ST_WARNING) return;
    if (!category) category = category_of(status);
    if (host && host->version == 3 && host->logger3) {
        host->logger3(host->environment, status, category, text);
        return;
    }
    if (!host || !host->logger2) {
        if (status >= ST_ERROR) fprintf(stderr, "%s (%s): %s\n", name ? name : HOSMC_MODEL_IDENTIFIER, category, text);
        return;
    }
    char local[2 * HOSMC_MESSAGE_SIZE + 1]; /* no allocation for a message of our own size */
    size_t length = strlen(text), j = 0;
    char *escaped = 2 * length + 1 <= sizeof local ? local : (char *)malloc(2 * length + 1);
    if (!escaped) return;
    for (size_t i = 0; i < length; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    host->logger2(host->environment, name ? name : "", status, category, escaped);
    if (escaped != local) free(escaped);
}

void hosmc_say(Instance *inst, int status, const char *format, ...) {
    char text[HOSMC_MESSAGE_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    hosmc_deliver(&inst->host, inst->name, status, category_of(status), text, inst->logging_on);
}

/* ---- the live instances --------------------------------------------------------------------------- */

#define MAX_INSTANCES 1024
#define QUARANTINE 64
static void *volatile live[MAX_INSTANCES];
static void *volatile quarantine[QUARANTINE];
static volatile unsigned long quarantine_next;

#if defined(_MSC_VER)
#include <windows.h>
#define TAKE(slot, value) (InterlockedCompareExchangePointer((PVOID volatile *)(slot), (value), NULL) == NULL)
#define CLEAR(slot) InterlockedExchangePointer((PVOID volatile *)(slot), NULL)
#define READ(slot) (*(slot))
#define SWAP(slot, value) InterlockedExchangePointer((PVOID volatile *)(slot), (value))
#define NEXT(counter) ((unsigned long)InterlockedIncrement((volatile LONG *)(counter)) - 1)
#else
#define TAKE(slot, value) __atomic_compare_exchange_n((slot), &(void *){NULL}, (value), 0, __ATOMIC_SEQ_CST, \
                                                      __ATOMIC_SEQ_CST)
#define CLEAR(slot) __atomic_store_n((slot), NULL, __ATOMIC_SEQ_CST)
#define READ(slot) __atomic_load_n((slot), __ATOMIC_SEQ_CST)
#define SWAP(slot, value) __atomic_exchange_n((slot), (value), __ATOMIC_SEQ_CST)
#define NEXT(counter) __atomic_fetch_add((counter), 1, __ATOMIC_SEQ_CST)
#endif

static int add_live(Instance *inst) {
    for (int i = 0; i < MAX_INSTANCES; i++)
        if (TAKE(&live[i], (void *)inst)) return 1;
    return 0;
}

static int remove_live(Instance *inst) {
    for (int i = 0; i < MAX_INSTANCES; i++)
        if (READ(&live[i]) == (void *)inst) {
            CLEAR(&live[i]);
            return 1;
        }
    return 0;
}

static Instance *live_one(void *c) {
    for (int i = 0; c && i < MAX_INSTANCES; i++)
        if (READ(&live[i]) == c) return (Instance *)c;
    return NULL;
}

/* The instance behind c, or NULL after a message on stderr (a dead instance's logger may be gone too). */
Instance *hosmc_lookup(void *c, const char *function) {
    Instance *inst = live_one(c);
    if (!inst)
        fprintf(stderr, "%s: %s called with %s, not a live instance of this FMU (freed, or never instantiated)\n",
                HOSMC_MODEL_IDENTIFIER, function, c ? "a component pointer" : "a NULL component");
    return inst;
}

/* ---- the state machine -------------------------------------------------------------------------- */

/* Enter a call: the instance live, its back end able to serve, the state allowed. On refusal *status says what
 * to return. */
Instance *hosmc_enter(void *c, const char *function, int allowed, int *status) {
    Instance *inst = hosmc_lookup(c, function);
    *status = ST_ERROR;
    if (!inst) return NULL;
    if (!hosmc_backend_alive(inst, function)) {
        inst->state = HOSMC_FATAL;
        *status = ST_FATAL;
        return NULL;
    }
    if (!(inst->state & allowed)) {
        hosmc_say(inst, ST_ERROR, "%s: %s is not allowed in state %s (%s)%s", inst->name, function,
                  inst->front->state_name(inst->state), inst->front->rules,
                  inst->state == inst->front->error_state ? inst->front->after_error : "");
        *status = inst->state == HOSMC_FATAL ? ST_FATAL : ST_ERROR;
        return NULL;
    }
    return inst;
}

/* What a status from the back end does to the state; HOSMC_REFUSED leaves it as it was. */
int hosmc_settle(Instance *inst, int status, int next_state) {
    if (status == HOSMC_REFUSED) return ST_ERROR;
    if (status >= ST_FATAL) inst->state = HOSMC_FATAL;
    else if (status >= ST_ERROR) inst->state = inst->front->error_state;
    else if (next_state) inst->state = next_state;
    return status;
}

void hosmc_enter_error_state(void *c, int status) {
    Instance *inst = live_one(c);
    if (inst && inst->state != HOSMC_FATAL) inst->state = status >= ST_FATAL ? HOSMC_FATAL : inst->front->error_state;
}

/* ---- instances ---------------------------------------------------------------------------------- */

Instance *hosmc_open(const Front *front, const Host *host, const char *name, const char *folder, int visible,
                     int logging_on) {
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->front = front;
    snprintf(inst->name, sizeof inst->name, "%s", name);
    inst->host = *host;
    inst->logging_on = logging_on;
    inst->state = HOSMC_INSTANTIATED;
    char why[2 * HOSMC_MESSAGE_SIZE] = ""; /* the Python host's search for an interpreter says much */
    if (hosmc_backend_open(inst, folder, visible, why, sizeof why) != 0) {
        if (why[0]) {
            char text[2 * HOSMC_MESSAGE_SIZE + 512];
            snprintf(text, sizeof text, "%s: %sInstantiate%s: %s", name, front->prefix,
                     front->version == 3 ? "CoSimulation" : "", why);
            hosmc_deliver(host, name, ST_ERROR, "logStatusError", text, 1);
        }
        free(inst);
        return NULL;
    }
    if (!add_live(inst)) {
        hosmc_say(inst, ST_ERROR, "%s: %sInstantiate%s: %d instances of this FMU are alive already, the most it keeps",
                  name, front->prefix, front->version == 3 ? "CoSimulation" : "", MAX_INSTANCES);
        hosmc_backend_close(inst);
        free(inst);
        return NULL;
    }
    return inst;
}

static void free_states(Instance *inst) {
    for (FmuState *s = inst->states, *next; s; s = next) {
        next = s->next;
        hosmc_backend_state_free(inst, s->object);
        free(s);
    }
    inst->states = NULL;
}

void hosmc_free(void *c, const char *function) {
    if (!c) return; /* like free(NULL) */
    Instance *inst = hosmc_lookup(c, function);
    if (!inst || !remove_live(inst)) return; /* two threads freeing one instance: the first frees it */
    free_states(inst);
    hosmc_backend_close(inst);
    inst->backend = NULL;
    free(SWAP(&quarantine[NEXT(&quarantine_next) % QUARANTINE], (void *)inst));
}

int hosmc_set_debug_logging(void *c, const char *function, int on, size_t n, const char *const categories[]) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    static const char *known[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll"};
    for (size_t i = 0; i < n; i++) {
        int found = 0;
        for (size_t k = 0; categories && categories[i] && k < sizeof known / sizeof *known; k++)
            found |= !strcmp(categories[i], known[k]);
        if (!found) {
            hosmc_say(inst, ST_ERROR, "%s: %s: unknown log category %s (the model description lists "
                      "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal and logAll)", inst->name,
                      function, categories && categories[i] ? categories[i] : "(NULL)");
            return ST_ERROR;
        }
    }
    inst->logging_on = on;
    return ST_OK;
}

/* The experiment's times, checked; with next_state (FMI 3.0's fmi3EnterInitializationMode) Initialization Mode
 * is entered in the same call. */
int hosmc_setup(void *c, const char *function, int allowed, int tol_defined, double tol, double start,
                int stop_defined, double stop, int next_state) {
    int refused;
    Instance *inst = hosmc_enter(c, function, allowed, &refused);
    if (!inst) return refused;
    if (!isfinite(start) || (stop_defined && !(stop >= start)) || (tol_defined && !(tol > 0.0))) {
        hosmc_say(inst, ST_ERROR, "%s: %s: refused: startTime %g must be finite, stopTime %g (if defined) at least "
                  "startTime, tolerance %g (if defined) positive", inst->name, function, start, stop, tol);
        return ST_ERROR;
    }
    inst->time = start;
    inst->time_known = 1;
    int status = hosmc_backend_setup(inst, tol_defined, tol, start, stop_defined, stop);
    if (next_state && status <= ST_WARNING) {
        int entered = hosmc_backend_event(inst, BE_ENTER_INITIALIZATION);
        status = entered > status ? entered : status;
    }
    return hosmc_settle(inst, status, next_state);
}

/* A call that is one back-end event and, when it succeeds, a move to `next_state`. */
int hosmc_transition(void *c, const char *function, int allowed, int event, int next_state) {
    int refused;
    Instance *inst = hosmc_enter(c, function, allowed, &refused);
    if (!inst) return refused;
    return hosmc_settle(inst, hosmc_backend_event(inst, event), next_state);
}

int hosmc_reset(void *c, const char *function) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    int status = hosmc_backend_reset(inst);
    if (status <= ST_WARNING) inst->time_known = 0;
    return hosmc_settle(inst, status, HOSMC_INSTANTIATED);
}

/* ---- values and steps --------------------------------------------------------------------------- */

int hosmc_get_values(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values) {
    int status = hosmc_backend_get(inst, kind, ctype, vr, n, values);
    return status == HOSMC_REFUSED ? ST_ERROR : status; /* a failed read changes no state */
}

int hosmc_set_values(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values) {
    return hosmc_settle(inst, hosmc_backend_set(inst, kind, ctype, vr, n, values), 0);
}

int hosmc_check_step(Instance *inst, const char *function, double t, double h) {
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        hosmc_say(inst, ST_ERROR, "%s: %s refused: currentCommunicationPoint %.17g must be finite and "
                  "communicationStepSize %.17g finite and positive", inst->name, function, t, h);
        return ST_ERROR;
    }
    if (inst->time_known && t < inst->time - 1e-9 * fmax(1.0, fabs(inst->time))) {
        hosmc_say(inst, ST_ERROR, "%s: %s refused: currentCommunicationPoint %.17g s is before the end of the "
                  "last step, %.17g s (restore an FMU state to go back in time)", inst->name, function, t,
                  inst->time);
        return ST_ERROR;
    }
    return ST_OK;
}

/* One step of the back end; the time moves on when it succeeds. */
int hosmc_step(Instance *inst, double t, double h) {
    int status = hosmc_backend_step(inst, t, h);
    if (status <= ST_WARNING) {
        inst->time = t + h;
        inst->time_known = 1;
    }
    return status;
}

/* ---- FMU states --------------------------------------------------------------------------------- */

static FmuState *own_state(Instance *inst, void *s, const char *function) {
    for (FmuState *i = inst->states; i; i = i->next)
        if ((void *)i == s) return i;
    hosmc_say(inst, ST_ERROR, "%s: %s: the FMU state %p was not made by this instance (or was freed)", inst->name,
              function, s);
    return NULL;
}

static FmuState *new_state(Instance *inst, void *object, double time, int time_known) {
    FmuState *s = (FmuState *)calloc(1, sizeof(FmuState));
    if (!s) return NULL;
    s->owner = inst;
    s->object = object;
    s->time = time;
    s->time_known = time_known;
    s->next = inst->states;
    inst->states = s;
    return s;
}

int hosmc_get_fmu_state(void *c, const char *function, void **s) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    if (!s) {
        hosmc_say(inst, ST_ERROR, "%s: %s: NULL state pointer", inst->name, function);
        return ST_ERROR;
    }
    FmuState *existing = *s ? own_state(inst, *s, function) : NULL;
    if (*s && !existing) return ST_ERROR;
    void *object = NULL;
    int status = hosmc_backend_state_get(inst, &object);
    if (status > ST_WARNING || status == HOSMC_REFUSED) return ST_ERROR; /* nothing changed */
    if (existing) { /* the standard: a non-NULL *s is overwritten with the current state */
        hosmc_backend_state_free(inst, existing->object);
        existing->object = object;
        existing->time = inst->time;
        existing->time_known = inst->time_known;
        existing->machine_state = inst->state;
        return status;
    }
    FmuState *made = new_state(inst, object, inst->time, inst->time_known);
    if (!made) {
        hosmc_backend_state_free(inst, object);
        hosmc_say(inst, ST_ERROR, "%s: %s: out of memory", inst->name, function);
        return ST_ERROR;
    }
    made->machine_state = inst->state;
    *s = made;
    return status;
}

/* The machine state after a restore. FMI 3.0: the one the state was taken in (an FMU state holds all that is
 * needed to go on, 2.2.6.1), Step Mode for a deserialized one (its machine state is not serialized). FMI 2.0:
 * Error and Step Failed become Step Complete, any other state stays. */
static int restored_state(const Instance *inst, const FmuState *state) {
    if (inst->front->version == 3) return state->machine_state ? state->machine_state : HOSMC_STEP_COMPLETE;
    if (inst->state == HOSMC_ERROR || inst->state == HOSMC_STEP_FAILED) return HOSMC_STEP_COMPLETE;
    return inst->state;
}

int hosmc_set_fmu_state(void *c, const char *function, void *s) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, function);
    if (!state) return ST_ERROR;
    int status = hosmc_backend_state_set(inst, state->object);
    if (status > ST_WARNING || status == HOSMC_REFUSED) return ST_ERROR; /* refused: the instance as it was */
    inst->time = state->time;
    inst->time_known = state->time_known;
    inst->state = restored_state(inst, state);
    return status;
}

int hosmc_free_fmu_state(void *c, const char *function, void **s) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    if (!s || !*s) return ST_OK; /* freeing NULL is allowed */
    if (!own_state(inst, *s, function)) return ST_ERROR;
    for (FmuState **p = &inst->states; *p; p = &(*p)->next) {
        if ((void *)*p == *s) {
            FmuState *gone = *p;
            *p = gone->next;
            hosmc_backend_state_free(inst, gone->object);
            free(gone);
            break;
        }
    }
    *s = NULL;
    return ST_OK;
}

/* the serialized bytes of one of this instance's states (malloc'd), or NULL after a message */
static unsigned char *serialized(Instance *inst, void *s, const char *function, size_t *size) {
    FmuState *state = own_state(inst, s, function);
    unsigned char *data = NULL;
    if (!state) return NULL;
    int status = hosmc_backend_state_bytes(inst, state->object, &data, size);
    if (status > ST_WARNING || status == HOSMC_REFUSED || !data) {
        free(data);
        return NULL;
    }
    return data;
}

int hosmc_serialized_size(void *c, const char *function, void *s, size_t *size) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    if (!size) {
        hosmc_say(inst, ST_ERROR, "%s: %s: NULL size pointer", inst->name, function);
        return ST_ERROR;
    }
    size_t length = 0;
    unsigned char *data = serialized(inst, s, function, &length);
    if (!data) return ST_ERROR;
    free(data);
    *size = length;
    return ST_OK;
}

int hosmc_serialize(void *c, const char *function, void *s, void *out, size_t size) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    size_t length = 0;
    unsigned char *data = serialized(inst, s, function, &length);
    if (!data) return ST_ERROR;
    int status = ST_OK;
    if (!out) {
        hosmc_say(inst, ST_ERROR, "%s: %s: the buffer is NULL (a buffer of the %zu bytes the serialized size said is "
                  "needed); nothing was written", inst->name, function, length);
        status = ST_ERROR;
    } else if (size != length) {
        hosmc_say(inst, ST_ERROR, "%s: %s: the buffer given is %zu bytes and the serialized state is %zu bytes: they "
                  "must be equal (ask for the serialized size first; the state may have changed since); nothing was "
                  "written", inst->name, function, size, length);
        status = ST_ERROR;
    } else {
        memcpy(out, data, length);
    }
    free(data);
    return status;
}

int hosmc_deserialize(void *c, const char *function, const void *in, size_t size, void **s) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    if (!in || !s || size == 0 || size > HOSMC_MAX_STATE_BYTES) {
        hosmc_say(inst, ST_ERROR, "%s: %s: refused a state of %zu bytes (it must be 1 to %u bytes, with non-NULL "
                  "pointers); the slave is unchanged", inst->name, function, size, HOSMC_MAX_STATE_BYTES);
        return ST_ERROR;
    }
    void *object = NULL;
    int status = hosmc_backend_state_load(inst, (const unsigned char *)in, size, &object);
    if (status > ST_WARNING || status == HOSMC_REFUSED || !object) return ST_ERROR; /* the instance as it was */
    FmuState *made = new_state(inst, object, 0.0, 0);
    if (!made) {
        hosmc_backend_state_free(inst, object);
        return ST_ERROR;
    }
    *s = made;
    return status;
}

/* An error naming why, in any state but Fatal (a Fatal instance answers Fatal, as to every other call). */
int hosmc_not_provided(void *c, const char *function, const char *why) {
    int refused;
    Instance *inst = hosmc_enter(c, function, HOSMC_ALL_BUT_FATAL, &refused);
    if (!inst) return refused;
    hosmc_say(inst, ST_ERROR, "%s: %s is not provided by this FMU (%s)", inst->name, function, why);
    return ST_ERROR;
}
