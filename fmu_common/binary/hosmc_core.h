/*
 * The core that the FMI 2.0 front (fmi2_binary.c) and the FMI 3.0 front (fmi3_binary.c) share: the
 * interpreter, the registry of live instances, messages, calls into the adapter, the direct binding and FMU
 * states. A front owns what its standard defines: the signatures, the resource location's form, the state
 * masks of its calls and the names in its messages (a Front).
 *
 * Every function here but hosmc_deliver takes an instance that `enter` returned, and the GIL where it says so.
 * Built with -fvisibility=hidden: only the fronts' fmi2* / fmi3* functions are exported.
 */
#ifndef HOSMC_CORE_H
#define HOSMC_CORE_H

#include <Python.h>
#include <stddef.h>

#include "hosmc_binding.h"

#if !defined(HOSMC_MODEL_IDENTIFIER) || !defined(HOSMC_GUID) || !defined(HOSMC_SLAVE_MODULE) || \
    !defined(HOSMC_SLAVE_CLASS)
#error "define HOSMC_MODEL_IDENTIFIER, HOSMC_GUID, HOSMC_SLAVE_MODULE and HOSMC_SLAVE_CLASS"
#endif

/* Statuses: FMI 2.0 and FMI 3.0 number them alike (fmi2OK == fmi3OK == 0, ..., fatal == 4). */
enum { ST_OK, ST_WARNING, ST_DISCARD, ST_ERROR, ST_FATAL };

#define MESSAGE_SIZE 8192
#define ALL_BUT_FATAL (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | \
                       HOSMC_TERMINATED | HOSMC_ERROR)

/* The Python C API, resolved once from the process (the binary links no libpython). */
struct PythonApi {
    int (*is_initialized)(void);
    int (*is_finalizing)(void);
    PyGILState_STATE (*ensure)(void);
    void (*release)(PyGILState_STATE);
    void (*incref)(PyObject *);
    void (*decref)(PyObject *);
    PyObject *(*import)(const char *);
    PyObject *(*getattr)(PyObject *, const char *);
    PyObject *(*call)(PyObject *, PyObject *);
    PyObject *(*vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*tuple_new)(Py_ssize_t);
    int (*tuple_set)(PyObject *, Py_ssize_t, PyObject *);
    Py_ssize_t (*tuple_size)(PyObject *);
    PyObject *(*tuple_get)(PyObject *, Py_ssize_t);
    PyObject *(*long_from_unsigned)(unsigned long);
    PyObject *(*long_from_long)(long);
    PyObject *(*long_from_long_long)(long long);
    long (*long_as_long)(PyObject *);
    long long (*long_as_long_long)(PyObject *);
    PyObject *(*float_from)(double);
    double (*float_as)(PyObject *);
    PyObject *(*bool_from)(long);
    PyObject *(*str_from_fs)(const char *);
    PyObject *(*str_from)(const char *);
    const char *(*str_as)(PyObject *);
    PyObject *(*bytes_from)(const char *, Py_ssize_t);
    int (*bytes_as)(PyObject *, char **, Py_ssize_t *);
    int (*is_true)(PyObject *);
    PyObject *(*occurred)(void);
    void (*fetch)(PyObject **, PyObject **, PyObject **);
    void (*clear)(void);
    PyObject *(*str)(PyObject *);
    int (*get_buffer)(PyObject *, Py_buffer *, int);
    void (*release_buffer)(Py_buffer *);
    int (*contains)(PyObject *, PyObject *);
    int (*list_insert)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *none;
};
extern struct PythonApi py;

/* What a front's standard defines, for the core's messages and state changes. */
typedef struct Front {
    int version;               /* 2 or 3: the adapter's fmi argument */
    const char *prefix;        /* "fmi2", "fmi3": the functions' names in messages */
    const char *rules;         /* where the state machine is defined, for refusals */
    const char *after_error;   /* what may be called after an error */
    int error_state;           /* where an fmiError leaves the instance (FMI 2.0 Error, FMI 3.0 Terminated) */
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

typedef struct {
    void *address;
    unsigned char kind; /* 0: not bound (the call goes through the adapter); else HOSMC_KIND_* + 1 */
    unsigned char writable;
} Slot;

typedef struct FmuState FmuState;

typedef struct Instance {
    struct Instance *next;
    const Front *front;
    char *name;
    Host host;
    int logging_on;
    int state;
    PyObject *adapter;  /* the adapter's Instance */
    PyObject *step;     /* the slave's direct step, or NULL */
    Py_buffer *views;   /* the slave's buffers, held */
    size_t view_count;
    Slot *slots;        /* indexed by value reference */
    size_t slot_count;
    unsigned *extent;   /* FMI 3.0: values per value reference (1 a scalar, k an array head, 0 none) */
    size_t extent_count;
    double time;        /* the end of the last step, or the start time */
    int time_known;     /* after a deserialized state, the time is not known */
    FmuState *states;
} Instance;

struct FmuState {
    FmuState *next;
    Instance *owner;
    PyObject *object;
    double time;
    int time_known;
    int machine_state; /* the instance's state when it was taken (0: unknown, a deserialized state) */
};

/* How values cross the C API, for the adapter's path */
enum { C_DOUBLE, C_INT32, C_INT64, C_INT_BOOLEAN, C_BOOL, C_STRING };

/* messages */
void hosmc_deliver(const Host *host, const char *name, int status, const char *category, const char *text,
                   int logging_on);
void say(Instance *inst, int status, const char *format, ...) __attribute__((format(printf, 3, 4)));

/* instances: open (NULL after a message through `host`), enter a call, settle its status, free */
Instance *open_instance_core(const Front *front, const Host *host, const char *name, const char *folder, int visible,
                             int logging_on);
Instance *lookup(void *c, const char *function);
Instance *enter(void *c, const char *function, int allowed, PyGILState_STATE *gil, int *status);
int settle(Instance *inst, int status, int next_state);
void enter_error_state(void *c, int status); /* a live instance to the front's error state (Fatal for fatal) */
void free_instance_core(void *c, const char *function);
#define LEAVE(gil, value) do { int r_ = (value); py.release(gil); return r_; } while (0)

/* the resources folder: 1 when it exists and holds the slave module, else 0 with a reason. resource_folder
 * reads a location: a file URI (RFC 8089, percent-decoded: FMI 2.0's form) or an absolute path taken as it is
 * (FMI 3.0's form, 2.3.1). */
int check_resources(const char *folder, const char *origin, char *why, size_t size);
int resource_folder(const char *location, const char *argument, char *out, size_t size, char *why,
                    size_t why_size); /* argument: the standard's name of it, for the messages */

/* calls into the adapter (with the GIL) */
int invoke(Instance *inst, const char *method, PyObject *args, PyObject **payload);
PyObject *tuple_of(int count, ...);
PyObject *none_ref(void);
int adapter_get(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values);
int adapter_set(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values);

/* the direct binding */
void bind(Instance *inst);
void unbind(Instance *inst);
int bound(const Instance *inst, const unsigned vr[], size_t n, int kind, int write);

/* calls whose whole body both fronts share; each returns the status to give the host */
int step_core(Instance *inst, double t, double h);        /* with the GIL; checks done by the caller */
int check_step(Instance *inst, const char *function, double t, double h); /* ST_OK or ST_ERROR, no GIL */
int transition(void *c, const char *function, int allowed, const char *method, int next_state);
int reset_core(void *c, const char *function);
int set_debug_logging_core(void *c, const char *function, int on, size_t n, const char *const categories[]);
int get_fmu_state_core(void *c, const char *function, void **s);
int set_fmu_state_core(void *c, const char *function, void *s);
int free_fmu_state_core(void *c, const char *function, void **s);
int serialized_size_core(void *c, const char *function, void *s, size_t *size);
int serialize_core(void *c, const char *function, void *s, void *out, size_t size);
int deserialize_core(void *c, const char *function, const void *in, size_t size, void **s);
int not_provided(void *c, const char *function, const char *why);

#endif
