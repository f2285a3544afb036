/*
 * The hosmc FMI 2.0 co-simulation binary: one per FMU, written for any pythonfmu slave.
 *
 * It implements the FMI 2.0 co-simulation interface itself and drives the slave through pythonfmu's Python
 * API, by way of fmu_common/adapter.py (the half that knows the variables). This half owns:
 *   - the resource URI (RFC 8089: file:/p, file:///p, file://localhost/p, percent-decoded) and the checks
 *     of fmi2Instantiate (GUID, fmuType, resources folder holding the slave module);
 *   - the state machine of FMI 2.0 section 4.2.4: a call in a state where it is not allowed answers fmi2Error
 *     with a message naming the call and the state; an error from the model moves the instance to Error;
 *   - the interpreter: the host's own when the host is Python, else one found in a documented order
 *     (README "Where Python comes from"), started once per process and finalized once at exit; every call
 *     takes the GIL with PyGILState_Ensure, so instances may be created, stepped and freed in any thread;
 *   - a registry of live instances (a freed or foreign pointer is an error, not a crash) and of FMU states;
 *   - the direct binding (hosmc_binding.h): inputs and outputs held in the slave's buffers, read and written
 *     here without Python, and the slave's step called without the adapter.
 * It links only libdl and libpthread: the Python C API is resolved at run time from the process.
 *
 * Build-time definitions: HOSMC_MODEL_IDENTIFIER, HOSMC_GUID, HOSMC_SLAVE_MODULE, HOSMC_SLAVE_CLASS; and
 * HOSMC_NO_BINDING for the benchmarks' ablation build (no direct binding).
 */
#define _GNU_SOURCE
#include <Python.h>
#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "hosmc_binding.h"

#if !defined(HOSMC_MODEL_IDENTIFIER) || !defined(HOSMC_GUID) || !defined(HOSMC_SLAVE_MODULE) || \
    !defined(HOSMC_SLAVE_CLASS)
#error "define HOSMC_MODEL_IDENTIFIER, HOSMC_GUID, HOSMC_SLAVE_MODULE and HOSMC_SLAVE_CLASS"
#endif

extern char **environ;

/* ---- the Python C API, resolved once from the process ------------------------------------------- */

static struct {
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
    long (*long_as_long)(PyObject *);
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
} py;

static pthread_mutex_t global_lock = PTHREAD_MUTEX_INITIALIZER; /* the registry; never held while waiting for
                                                                   the GIL or for python_lock */
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER; /* finding and starting the interpreter */
static int python_ready = 0;      /* py is resolved and an interpreter runs */
static int started_python = 0;    /* this library started it: it finalizes it at exit */
static pthread_t python_thread;   /* the thread that started it: Python's main thread */
static PyObject *slave_class, *open_instance; /* from the slave module, once per process */

#define MESSAGE_SIZE 8192

/* ---- messages ----------------------------------------------------------------------------------- */

typedef struct FmuState FmuState;

typedef struct {
    void *address;
    unsigned char kind; /* 0: not bound (the call goes through the adapter); else HOSMC_KIND_* + 1 */
    unsigned char writable;
} Slot;

typedef struct Instance {
    struct Instance *next;
    char *name;
    fmi2CallbackFunctions cb;
    int logging_on;
    int state;
    PyObject *adapter;  /* the adapter's Instance */
    PyObject *step;     /* the slave's direct step, or NULL */
    Py_buffer *views;   /* the slave's buffers, held */
    size_t view_count;
    Slot *slots;        /* indexed by value reference */
    size_t slot_count;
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
};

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

static const char *category_of(fmi2Status status) {
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* The logger takes a format string: every '%' of the text is doubled, so no host formats our text. */
static void deliver(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status, const char *category,
                    const char *text, int logging_on) {
    if (!logging_on && status < fmi2Warning) return;
    if (!cb || !cb->logger) {
        if (status >= fmi2Error) fprintf(stderr, "%s (%s): %s\n", name ? name : HOSMC_MODEL_IDENTIFIER, category, text);
        return;
    }
    size_t length = strlen(text), j = 0;
    char *escaped = (char *)malloc(2 * length + 1);
    if (!escaped) return;
    for (size_t i = 0; i < length; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    cb->logger(cb->componentEnvironment, name ? name : "", status, category ? category : category_of(status), escaped);
    free(escaped);
}

static void say(Instance *inst, fmi2Status status, const char *format, ...) {
    char text[MESSAGE_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    deliver(&inst->cb, inst->name, status, category_of(status), text, inst->logging_on);
}

/* ---- the registry of live instances ------------------------------------------------------------- */

static Instance *live = NULL;
#define QUARANTINE 64 /* freed instances kept a while, so that a stale pointer is never a new instance */
static Instance *quarantine[QUARANTINE];
static size_t quarantine_next = 0;

static int is_live(Instance *inst) {
    for (Instance *i = live; i; i = i->next)
        if (i == inst) return 1;
    return 0;
}

/* The instance behind c, or NULL after a message on stderr (a dead instance's logger may be gone too). */
static Instance *lookup(fmi2Component c, const char *function) {
    pthread_mutex_lock(&global_lock);
    Instance *inst = is_live((Instance *)c) ? (Instance *)c : NULL;
    pthread_mutex_unlock(&global_lock);
    if (!inst)
        fprintf(stderr, "%s: %s called with %s, not a live instance of this FMU (freed, or never instantiated)\n",
                HOSMC_MODEL_IDENTIFIER, function, c ? "a component pointer" : "a NULL component");
    return inst;
}

/* ---- the interpreter ---------------------------------------------------------------------------- */

static int resolve_python(char *error, size_t size) {
    const char *missing = NULL;
#define RESOLVE(field, symbol) \
    py.field = dlsym(RTLD_DEFAULT, symbol); \
    if (!py.field && !missing) missing = symbol;
    RESOLVE(is_initialized, "Py_IsInitialized") RESOLVE(ensure, "PyGILState_Ensure")
    RESOLVE(release, "PyGILState_Release") RESOLVE(incref, "Py_IncRef") RESOLVE(decref, "Py_DecRef")
    RESOLVE(import, "PyImport_ImportModule") RESOLVE(getattr, "PyObject_GetAttrString")
    RESOLVE(call, "PyObject_CallObject") RESOLVE(vectorcall, "PyObject_Vectorcall") RESOLVE(tuple_new, "PyTuple_New") RESOLVE(tuple_set, "PyTuple_SetItem")
    RESOLVE(tuple_size, "PyTuple_Size") RESOLVE(tuple_get, "PyTuple_GetItem")
    RESOLVE(long_from_unsigned, "PyLong_FromUnsignedLong") RESOLVE(long_from_long, "PyLong_FromLong")
    RESOLVE(long_as_long, "PyLong_AsLong") RESOLVE(float_from, "PyFloat_FromDouble")
    RESOLVE(float_as, "PyFloat_AsDouble") RESOLVE(bool_from, "PyBool_FromLong")
    RESOLVE(str_from_fs, "PyUnicode_DecodeFSDefault") RESOLVE(str_from, "PyUnicode_FromString")
    RESOLVE(str_as, "PyUnicode_AsUTF8") RESOLVE(bytes_from, "PyBytes_FromStringAndSize")
    RESOLVE(bytes_as, "PyBytes_AsStringAndSize") RESOLVE(is_true, "PyObject_IsTrue")
    RESOLVE(occurred, "PyErr_Occurred") RESOLVE(fetch, "PyErr_Fetch") RESOLVE(clear, "PyErr_Clear")
    RESOLVE(str, "PyObject_Str") RESOLVE(get_buffer, "PyObject_GetBuffer")
    RESOLVE(release_buffer, "PyBuffer_Release") RESOLVE(contains, "PySequence_Contains")
    RESOLVE(list_insert, "PyList_Insert") RESOLVE(none, "_Py_NoneStruct")
#undef RESOLVE
    py.is_finalizing = dlsym(RTLD_DEFAULT, "Py_IsFinalizing"); /* 3.13 */
    if (!py.is_finalizing) py.is_finalizing = dlsym(RTLD_DEFAULT, "_Py_IsFinalizing");
    if (missing) {
        snprintf(error, size, "the Python library lacks %s", missing);
        return 0;
    }
    return 1;
}

/* What a candidate interpreter says of itself: its version, libpython, home and sys.path. */
typedef struct {
    char version[16], libpython[4096], home[4096];
    char *path; /* sys.path entries, one a line */
    int numpy;
} Probe;

static const char PROBE[] =
    "import sys, sysconfig, os\n"
    "try:\n import numpy; ok = 1\nexcept Exception: ok = 0\n"
    "lib = os.path.join(sysconfig.get_config_var('LIBDIR') or '', sysconfig.get_config_var('INSTSONAME') or '')\n"
    "print('version=%d.%d' % sys.version_info[:2]); print('numpy=%d' % ok); print('libpython=' + lib)\n"
    "print('home=' + sys.base_prefix)\n"
    "for p in sys.path: print('path=' + p)\n";

/* Run `executable -c PROBE` (60 s at most) and read its answer; 0 with a reason on failure. */
static int probe(const char *executable, Probe *out, char *why, size_t size) {
    memset(out, 0, sizeof *out);
    int pipe_fd[2];
    if (pipe(pipe_fd) != 0) { snprintf(why, size, "pipe failed"); return 0; }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, pipe_fd[1], 1);
    posix_spawn_file_actions_addclose(&actions, pipe_fd[0]);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", 1 /* O_WRONLY */, 0);
    char *argv[] = {(char *)executable, "-c", (char *)PROBE, NULL};
    pid_t pid;
    int spawned = posix_spawnp(&pid, executable, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(pipe_fd[1]);
    if (spawned != 0) {
        close(pipe_fd[0]);
        snprintf(why, size, "cannot run it (%s)", strerror(spawned));
        return 0;
    }
    size_t capacity = 65536, length = 0;
    char *text = (char *)malloc(capacity);
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (;;) {
        struct pollfd fd = {pipe_fd[0], POLLIN, 0};
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        int left_ms = 60000 - (int)((now.tv_sec - start.tv_sec) * 1000 + (now.tv_nsec - start.tv_nsec) / 1000000);
        if (left_ms <= 0 || poll(&fd, 1, left_ms) <= 0) { kill(pid, SIGKILL); break; }
        if (length + 4096 >= capacity) text = (char *)realloc(text, capacity *= 2);
        ssize_t got = read(pipe_fd[0], text + length, capacity - length - 1);
        if (got <= 0) break;
        length += (size_t)got;
    }
    close(pipe_fd[0]);
    int status = 0;
    waitpid(pid, &status, 0);
    text[length] = '\0';
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        free(text);
        snprintf(why, size, "it did not answer (exit status %d)", status);
        return 0;
    }
    size_t path_length = 0;
    out->path = (char *)calloc(length + 1, 1);
    for (char *line = strtok(text, "\n"); line; line = strtok(NULL, "\n")) {
        if (!strncmp(line, "version=", 8)) snprintf(out->version, sizeof out->version, "%s", line + 8);
        else if (!strncmp(line, "numpy=", 6)) out->numpy = line[6] == '1';
        else if (!strncmp(line, "libpython=", 10)) snprintf(out->libpython, sizeof out->libpython, "%s", line + 10);
        else if (!strncmp(line, "home=", 5)) snprintf(out->home, sizeof out->home, "%s", line + 5);
        else if (!strncmp(line, "path=", 5)) {
            path_length += (size_t)sprintf(out->path + path_length, "%s\n", line + 5);
        }
    }
    free(text);
    char wanted[16];
    snprintf(wanted, sizeof wanted, "%d.%d", PY_MAJOR_VERSION, PY_MINOR_VERSION);
    struct stat info;
    if (strcmp(out->version, wanted) != 0)
        snprintf(why, size, "it is Python %s, this FMU was built for Python %s", out->version, wanted);
    else if (!out->numpy)
        snprintf(why, size, "it cannot import numpy");
    else if (stat(out->libpython, &info) != 0)
        snprintf(why, size, "it has no shared libpython (%s): a Python built with --enable-shared is needed",
                 out->libpython);
    else
        return 1;
    free(out->path);
    out->path = NULL;
    return 0;
}

/* The first line "key=value" of resources/hosmc_python.txt with this key, or "" */
static void recorded(const char *resources, const char *key, char *out, size_t size) {
    char path[4096], line[4096];
    out[0] = '\0';
    snprintf(path, sizeof path, "%s/hosmc_python.txt", resources);
    FILE *file = fopen(path, "r");
    if (!file) return;
    size_t key_length = strlen(key);
    while (fgets(line, sizeof line, file)) {
        line[strcspn(line, "\r\n")] = '\0';
        if (!strncmp(line, key, key_length) && line[key_length] == '=') {
            snprintf(out, size, "%s", line + key_length + 1);
            break;
        }
    }
    fclose(file);
}

/* At exit: Py_FinalizeEx waits for Python's main thread, which is the thread that started the interpreter.
 * Called from another thread (that one may have ended: libcosim starts FMUs in worker threads), it would wait
 * for ever, so then the interpreter is left to the end of the process. */
static void cleanup_python(void) {
    if (!started_python || !py.is_initialized || !py.is_initialized()) return;
    if (!pthread_equal(pthread_self(), python_thread)) return;
    void (*finalize)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "Py_FinalizeEx");
    if (!finalize) return;
    py.ensure(); /* the thread state Py_FinalizeEx needs; it ends with the interpreter */
    finalize();
    started_python = 0;
}

/* Start an interpreter from the probed installation, with its sys.path. */
static int start_python(const Probe *found, char *error, size_t size) {
    if (!dlopen(found->libpython, RTLD_NOW | RTLD_GLOBAL)) { /* global: the stdlib's extensions need it */
        snprintf(error, size, "cannot load %s: %s", found->libpython, dlerror());
        return 0;
    }
    if (!resolve_python(error, size)) return 0;
    if (py.is_initialized()) return 1;
    void (*init_config)(PyConfig *) = dlsym(RTLD_DEFAULT, "PyConfig_InitPythonConfig");
    PyStatus (*set_string)(PyConfig *, wchar_t **, const char *) = dlsym(RTLD_DEFAULT, "PyConfig_SetBytesString");
    PyStatus (*initialize)(const PyConfig *) = dlsym(RTLD_DEFAULT, "Py_InitializeFromConfig");
    void (*clear)(PyConfig *) = dlsym(RTLD_DEFAULT, "PyConfig_Clear");
    int (*is_exception)(PyStatus) = dlsym(RTLD_DEFAULT, "PyStatus_Exception");
    PyThreadState *(*save_thread)(void) = dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!init_config || !set_string || !initialize || !clear || !is_exception || !save_thread) {
        snprintf(error, size, "%s lacks the embedding API", found->libpython);
        return 0;
    }
    PyConfig config;
    init_config(&config);
    config.install_signal_handlers = 0; /* the host owns its signals */
    PyStatus status = set_string(&config, &config.home, found->home);
    if (!is_exception(status)) status = initialize(&config);
    clear(&config);
    if (is_exception(status)) {
        snprintf(error, size, "cannot start Python from %s: %s", found->home, status.err_msg ? status.err_msg : "?");
        return 0;
    }
    PyObject *sys = py.import("sys"), *path = sys ? py.getattr(sys, "path") : NULL;
    if (path && found->path) { /* the probed interpreter's sys.path (a venv's site-packages among it) */
        char *copy = strdup(found->path), *saveptr = NULL;
        Py_ssize_t at = 0;
        for (char *entry = strtok_r(copy, "\n", &saveptr); entry; entry = strtok_r(NULL, "\n", &saveptr)) {
            PyObject *item = py.str_from_fs(entry);
            if (item && py.contains(path, item) == 0) py.list_insert(path, at++, item);
            if (item) py.decref(item);
        }
        free(copy);
    }
    if (py.occurred()) py.clear();
    if (path) py.decref(path);
    if (sys) py.decref(sys);
    save_thread(); /* release the GIL: every call takes it with PyGILState_Ensure, from any thread */
    started_python = 1;
    python_thread = pthread_self();
    /* This library stays loaded until the exit, where its handler finalizes the interpreter once. */
    Dl_info self;
    if (dladdr((void *)&start_python, &self) && self.dli_fname)
        dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    atexit(cleanup_python);
    return 1;
}

/* Join the process's interpreter, or find one and start it (README "Where Python comes from"). */
static int ensure_python(const char *resources, char *error, size_t size) {
    if (python_ready) return 1;
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (initialized && initialized()) { /* a Python host, or another hosmc FMU started it */
        if (!resolve_python(error, size)) return 0;
        python_ready = 1;
        return 1;
    }
    char candidates[3][4096], tried[3 * 4096 + 512] = "";
    const char *labels[3] = {"HOSMC_PYTHON", "recorded at build", "python3 on PATH"};
    const char *env = getenv("HOSMC_PYTHON");
    snprintf(candidates[0], sizeof candidates[0], "%s", env ? env : "");
    recorded(resources, "executable", candidates[1], sizeof candidates[1]);
    snprintf(candidates[2], sizeof candidates[2], "python3");
    for (int i = 0; i < 3; i++) {
        char why[4352];
        Probe found;
        if (!candidates[i][0]) {
            snprintf(why, sizeof why, "unset");
        } else if (probe(candidates[i], &found, why, sizeof why)) {
            int ok = start_python(&found, error, size);
            free(found.path);
            if (!ok) return 0;
            python_ready = 1;
            return 1;
        }
        size_t used = strlen(tried);
        snprintf(tried + used, sizeof tried - used, "%s%s (%s%s%s): %s", used ? "; " : "", labels[i],
                 candidates[i][0] ? candidates[i] : "", candidates[i][0] ? "" : "-", "", why);
    }
    snprintf(error, size, "no usable Python %d.%d with numpy was found. Tried, in order: %s. Set HOSMC_PYTHON to "
             "a Python %d.%d executable that has numpy (a venv's bin/python works)",
             PY_MAJOR_VERSION, PY_MINOR_VERSION, tried, PY_MAJOR_VERSION, PY_MINOR_VERSION);
    return 0;
}

/* ---- calls into Python -------------------------------------------------------------------------- */

/* The current exception as text (and cleared). */
static void exception_text(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.fetch(&type, &value, &tb);
    const char *name = "exception", *detail = "";
    PyObject *type_name = type ? py.getattr(type, "__name__") : NULL, *text = value ? py.str(value) : NULL;
    if (type_name) name = py.str_as(type_name);
    if (text) detail = py.str_as(text);
    snprintf(out, size, "%s: %s", name ? name : "exception", detail ? detail : "");
    if (type_name) py.decref(type_name);
    if (text) py.decref(text);
    if (type) py.decref(type);
    if (value) py.decref(value);
    if (tb) py.decref(tb);
    if (py.occurred()) py.clear();
}

/* Deliver the messages of an adapter result and return its status; *payload gets a new reference. */
static int take_result(Instance *inst, PyObject *result, PyObject **payload, const char *function) {
    if (payload) *payload = NULL;
    if (!result || py.tuple_size(result) != 3) {
        char text[MESSAGE_SIZE] = "the adapter gave no result";
        if (py.occurred()) exception_text(text, sizeof text);
        say(inst, fmi2Error, "%s: %s: %s", inst->name, function, text);
        if (result) py.decref(result);
        return fmi2Error;
    }
    int status = (int)py.long_as_long(py.tuple_get(result, 0));
    PyObject *messages = py.tuple_get(result, 2);
    Py_ssize_t count = py.tuple_size(messages);
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *m = py.tuple_get(messages, i);
        const char *category = py.str_as(py.tuple_get(m, 1)), *text = py.str_as(py.tuple_get(m, 2));
        if (text) deliver(&inst->cb, inst->name, (fmi2Status)py.long_as_long(py.tuple_get(m, 0)), category, text,
                          inst->logging_on);
    }
    if (payload) {
        *payload = py.tuple_get(result, 1);
        py.incref(*payload);
    }
    if (py.occurred()) py.clear();
    py.decref(result);
    return status;
}

/* adapter.method(*args): args is a new reference (stolen), NULL for no arguments */
static int invoke(Instance *inst, const char *method, PyObject *args, PyObject **payload) {
    PyObject *bound = py.getattr(inst->adapter, method), *result = NULL;
    if (bound) result = py.call(bound, args);
    if (bound) py.decref(bound);
    if (args) py.decref(args);
    return take_result(inst, result, payload, method);
}

static PyObject *tuple_of(int count, ...) { /* steals every item */
    PyObject *t = py.tuple_new(count);
    va_list items;
    va_start(items, count);
    for (int i = 0; i < count; i++) py.tuple_set(t, i, va_arg(items, PyObject *));
    va_end(items);
    return t;
}

static PyObject *none_ref(void) {
    py.incref(py.none);
    return py.none;
}

/* ---- the direct binding ------------------------------------------------------------------------- */

static void unbind(Instance *inst) {
    for (size_t i = 0; i < inst->view_count; i++) py.release_buffer(&inst->views[i]);
    free(inst->views);
    free(inst->slots);
    if (inst->step) py.decref(inst->step);
    inst->views = NULL;
    inst->slots = NULL;
    inst->step = NULL;
    inst->view_count = inst->slot_count = 0;
}

/* Take the slave's buffers and layout (hosmc_binding.h); anything unexpected leaves every call on the
 * adapter's path, which reads the same storage. Called with the GIL. */
static void bind(Instance *inst) {
#ifdef HOSMC_NO_BINDING /* the ablation build: every call through the adapter */
    (void)inst;
    return;
#endif
    PyObject *binding = NULL;
    if (invoke(inst, "binding", NULL, &binding) > fmi2Warning || !binding || binding == py.none) goto done;
    if (py.tuple_size(binding) != 4 || py.long_as_long(py.tuple_get(binding, 0)) != HOSMC_BINDING_VERSION) {
        say(inst, fmi2Warning, "%s: the slave's binding is not version %d: every call goes through Python",
            inst->name, HOSMC_BINDING_VERSION);
        goto done;
    }
    PyObject *buffers = py.tuple_get(binding, 1), *layout = py.tuple_get(binding, 2);
    Py_ssize_t nbuf = py.tuple_size(buffers), nslot = py.tuple_size(layout);
    if (nbuf < 0 || nslot < 0) goto done;
    inst->views = (Py_buffer *)calloc((size_t)nbuf + 1, sizeof(Py_buffer));
    for (Py_ssize_t i = 0; i < nbuf; i++) {
        if (py.get_buffer(py.tuple_get(buffers, i), &inst->views[i], PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS)) {
            py.clear();
            goto fail;
        }
        inst->view_count++;
    }
    size_t top = 0;
    for (Py_ssize_t i = 0; i < nslot; i++) {
        long vr = py.long_as_long(py.tuple_get(py.tuple_get(layout, i), 0));
        if (vr < 0 || vr > (1L << 24)) goto fail;
        if ((size_t)vr + 1 > top) top = (size_t)vr + 1;
    }
    inst->slots = (Slot *)calloc(top ? top : 1, sizeof(Slot));
    inst->slot_count = top;
    for (Py_ssize_t i = 0; i < nslot; i++) {
        PyObject *row = py.tuple_get(layout, i);
        long vr = py.long_as_long(py.tuple_get(row, 0)), kind = py.long_as_long(py.tuple_get(row, 1));
        long writable = py.long_as_long(py.tuple_get(row, 2)), b = py.long_as_long(py.tuple_get(row, 3));
        long index = py.long_as_long(py.tuple_get(row, 4));
        if (b < 0 || b >= nbuf || index < 0) goto fail;
        Py_buffer *view = &inst->views[b];
        const char *format = view->format ? view->format : "B";
        int real = kind == HOSMC_KIND_REAL && !strcmp(format, "d") && view->itemsize == sizeof(double);
        int flag = kind == HOSMC_KIND_BOOLEAN && !strcmp(format, "i") && view->itemsize == sizeof(int);
        if ((!real && !flag) || (index + 1) * view->itemsize > view->len) goto fail;
        inst->slots[vr].address = (char *)view->buf + index * view->itemsize;
        inst->slots[vr].kind = (unsigned char)(kind + 1);
        inst->slots[vr].writable = writable != 0;
    }
    inst->step = py.tuple_get(binding, 3);
    py.incref(inst->step);
    goto done;
fail:
    if (py.occurred()) py.clear();
    say(inst, fmi2Warning, "%s: the slave's binding is malformed: every call goes through Python", inst->name);
    unbind(inst);
done:
    if (binding) py.decref(binding);
}

static int bound(const Instance *inst, const fmi2ValueReference vr[], size_t n, int kind, int write) {
    if (!inst->slots || !vr) return 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= inst->slot_count) return 0;
        const Slot *slot = &inst->slots[vr[i]];
        if (slot->kind != kind + 1 || (write && !slot->writable)) return 0;
    }
    return 1;
}

/* ---- the state machine -------------------------------------------------------------------------- */

#define ALL_BUT_FATAL (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | \
                       HOSMC_TERMINATED | HOSMC_ERROR)
#define MAY_GET (HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | HOSMC_TERMINATED | HOSMC_ERROR)
#define MAY_SET (HOSMC_INSTANTIATED | HOSMC_INITIALIZATION_MODE | HOSMC_STEP_COMPLETE)
#define MAY_STATUS (HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED | HOSMC_TERMINATED)

/* Enter a call: the instance, the interpreter alive, the state allowed; the GIL taken when `gil` is given.
 * On refusal *status says what to return. */
static Instance *enter(fmi2Component c, const char *function, int allowed, PyGILState_STATE *gil, fmi2Status *status) {
    Instance *inst = lookup(c, function);
    *status = fmi2Error;
    if (!inst) return NULL;
    if (!py.is_initialized() || (py.is_finalizing && py.is_finalizing())) {
        say(inst, fmi2Fatal, "%s: %s: the Python interpreter is gone (the host finalized it)", inst->name, function);
        inst->state = HOSMC_FATAL;
        *status = fmi2Fatal;
        return NULL;
    }
    if (!(inst->state & allowed)) {
        say(inst, fmi2Error, "%s: %s is not allowed in state %s (FMI 2.0, section 4.2.4)%s", inst->name, function,
            state_name(inst->state),
            inst->state == HOSMC_ERROR ? "; after an error only fmi2Reset, fmi2SetFMUstate, fmi2Get* and "
                                         "fmi2FreeInstance are allowed" : "");
        *status = inst->state == HOSMC_FATAL ? fmi2Fatal : fmi2Error;
        return NULL;
    }
    if (gil) *gil = py.ensure();
    return inst;
}

/* What a status from the model does to the state; HOSMC_REFUSED leaves it as it was. */
static fmi2Status settle(Instance *inst, int status, int next_state) {
    if (status == HOSMC_REFUSED) return fmi2Error;
    if (status >= fmi2Fatal) inst->state = HOSMC_FATAL;
    else if (status >= fmi2Error) inst->state = HOSMC_ERROR;
    else if (next_state) inst->state = next_state;
    return (fmi2Status)status;
}

#define LEAVE(gil, value) do { fmi2Status r_ = (value); py.release(gil); return r_; } while (0)

/* ---- resources ---------------------------------------------------------------------------------- */

static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The local folder of a file URI (RFC 8089): file:/p, file:///p, file://localhost/p; a plain absolute path
 * is taken as it is. Percent-encoded octets are decoded; 0 with a reason when it is not a local folder. */
static int resource_folder(const char *uri, char *out, size_t size, char *why, size_t why_size) {
    if (!uri || !*uri) { snprintf(why, why_size, "no fmuResourceLocation was given"); return 0; }
    const char *p = uri;
    if (strncasecmp(p, "file:", 5) == 0) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost */
            p += 2;
            const char *end = strchr(p, '/');
            size_t authority = end ? (size_t)(end - p) : strlen(p);
            if (authority != 0 && !(authority == 9 && strncasecmp(p, "localhost", 9) == 0)) {
                snprintf(why, why_size, "the resource URI %s names the host '%.*s': only local files are supported",
                         uri, (int)authority, p);
                return 0;
            }
            p += authority;
        }
    } else if (uri[0] != '/') {
        snprintf(why, why_size, "the resource location %s is not a file URI", uri);
        return 0;
    }
    if (*p != '/') { snprintf(why, why_size, "the resource URI %s has no absolute path", uri); return 0; }
    size_t j = 0;
    int is_uri = p != uri;
    for (; *p && j + 1 < size; p++) {
        if (is_uri && *p == '%') {
            int hi = hex_value(p[1]), lo = hi < 0 ? -1 : hex_value(p[2]);
            if (lo < 0) { snprintf(why, why_size, "the resource URI %s has a malformed %%-escape", uri); return 0; }
            char decoded = (char)(hi * 16 + lo);
            if (!decoded) { snprintf(why, why_size, "the resource URI %s encodes a NUL byte", uri); return 0; }
            out[j++] = decoded;
            p += 2;
        } else if (is_uri && (*p == '?' || *p == '#')) {
            break; /* a query or fragment is not part of the path */
        } else {
            out[j++] = *p; /* a plain path is taken as it is */
        }
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
    struct stat info;
    char module[4400];
    if (stat(out, &info) != 0 || !S_ISDIR(info.st_mode)) {
        snprintf(why, why_size, "the resources folder %s (from %s) does not exist", out, uri);
        return 0;
    }
    snprintf(module, sizeof module, "%s/%s.py", out, HOSMC_SLAVE_MODULE);
    if (stat(module, &info) != 0) {
        snprintf(why, why_size, "the resources folder %s lacks the slave module %s.py", out, HOSMC_SLAVE_MODULE);
        return 0;
    }
    return 1;
}

/* The slave class and the adapter's open_instance, imported once per process, with the GIL and no C lock
 * (Python's import lock serializes the import itself; a thread that lost the race drops its copies). */
static int import_slave(const char *folder, char *error, size_t size) {
    if (slave_class) return 1;
    PyObject *cls = NULL, *opener = NULL;
    PyObject *sys = py.import("sys"), *path = sys ? py.getattr(sys, "path") : NULL, *entry = py.str_from_fs(folder);
    if (path && entry && py.contains(path, entry) == 0) py.list_insert(path, 0, entry);
    if (entry) py.decref(entry);
    if (path) py.decref(path);
    if (sys) py.decref(sys);
    PyObject *module = py.import(HOSMC_SLAVE_MODULE);
    if (module) {
        cls = py.getattr(module, HOSMC_SLAVE_CLASS);
        opener = cls ? py.getattr(module, "open_instance") : NULL;
        py.decref(module);
    }
    if (!cls || !opener) {
        char text[MESSAGE_SIZE];
        exception_text(text, sizeof text);
        snprintf(error, size, "cannot import %s.%s from %s: %s", HOSMC_SLAVE_MODULE, HOSMC_SLAVE_CLASS, folder, text);
        if (cls) py.decref(cls);
        return 0;
    }
    if (slave_class) { /* another thread finished first */
        py.decref(cls);
        py.decref(opener);
        return 1;
    }
    slave_class = cls;
    open_instance = opener;
    return 1;
}

/* ---- the FMI 2.0 API ---------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging_on) {
    char error[16384], text[16384 + 256], folder[4096];
    const char *label = name ? name : HOSMC_MODEL_IDENTIFIER;
#define REFUSE(...) do { snprintf(text, sizeof text, __VA_ARGS__); \
        deliver(functions, label, fmi2Error, "logStatusError", text, 1); return NULL; } while (0)
    if (!name || !*name) REFUSE("fmi2Instantiate: instanceName must be a non-empty string");
    if (type != fmi2CoSimulation)
        REFUSE("%s: fmi2Instantiate: this FMU supports co-simulation only, and fmuType %d (%s) was asked", label,
               (int)type, type == fmi2ModelExchange ? "Model Exchange" : "unknown");
    if (!guid || strcmp(guid, HOSMC_GUID) != 0)
        REFUSE("%s: fmi2Instantiate: GUID %s does not match this FMU's %s (FMI 2.0, 2.1.5: it must be identical)",
               label, guid ? guid : "(NULL)", HOSMC_GUID);
    if (!resource_folder(location, folder, sizeof folder, error, sizeof error))
        REFUSE("%s: fmi2Instantiate: %s", label, error);
    pthread_mutex_lock(&python_lock);
    int ready = ensure_python(folder, error, sizeof error);
    pthread_mutex_unlock(&python_lock);
    if (!ready) REFUSE("%s: fmi2Instantiate: %s", label, error);

    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) REFUSE("%s: fmi2Instantiate: out of memory", label);
    inst->name = strdup(name);
    if (functions) inst->cb = *functions;
    inst->logging_on = logging_on;
    inst->state = HOSMC_INSTANTIATED;
    PyGILState_STATE gil = py.ensure();
    int imported = import_slave(folder, error, sizeof error); /* under the GIL alone: an import may release it */
    PyObject *adapter = NULL;
    int status = fmi2Error;
    if (imported) {
        PyObject *result = py.call(open_instance, tuple_of(4, (py.incref(slave_class), slave_class), py.str_from(name),
                                                            py.str_from_fs(folder), py.bool_from(visible)));
        status = take_result(inst, result, &adapter, "fmi2Instantiate");
    } else {
        say(inst, fmi2Error, "%s: fmi2Instantiate: %s", name, error);
    }
    if (status > fmi2Warning || !adapter || adapter == py.none) {
        if (adapter) py.decref(adapter);
        py.release(gil);
        free(inst->name);
        free(inst);
        return NULL;
    }
    inst->adapter = adapter;
    bind(inst);
    py.release(gil);
    pthread_mutex_lock(&global_lock);
    inst->next = live;
    live = inst;
    pthread_mutex_unlock(&global_lock);
    return inst;
#undef REFUSE
}

static void free_states(Instance *inst) {
    for (FmuState *s = inst->states, *next; s; s = next) {
        next = s->next;
        if (s->object) py.decref(s->object);
        free(s);
    }
    inst->states = NULL;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return; /* like free(NULL) */
    Instance *inst = lookup(c, "fmi2FreeInstance");
    if (!inst) return;
    pthread_mutex_lock(&global_lock);
    for (Instance **p = &live; *p; p = &(*p)->next)
        if (*p == inst) { *p = inst->next; break; }
    Instance *oldest = quarantine[quarantine_next];
    quarantine[quarantine_next] = inst;
    quarantine_next = (quarantine_next + 1) % QUARANTINE;
    pthread_mutex_unlock(&global_lock);
    if (py.is_initialized() && !(py.is_finalizing && py.is_finalizing())) {
        PyGILState_STATE gil = py.ensure();
        unbind(inst);
        free_states(inst);
        if (inst->adapter) py.decref(inst->adapter);
        py.release(gil);
    } /* else the interpreter is gone, and with it every object this instance held */
    inst->adapter = NULL;
    free(inst->name);
    inst->name = NULL;
    free(oldest);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    fmi2Status refused;
    Instance *inst = enter(c, "fmi2SetDebugLogging", ALL_BUT_FATAL, NULL, &refused);
    if (!inst) return refused;
    static const char *known[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll"};
    for (size_t i = 0; i < n; i++) {
        int found = 0;
        for (size_t k = 0; categories && categories[i] && k < sizeof known / sizeof *known; k++)
            found |= !strcmp(categories[i], known[k]);
        if (!found) {
            say(inst, fmi2Error, "%s: fmi2SetDebugLogging: unknown log category %s (the model description lists "
                "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal and logAll)", inst->name,
                categories && categories[i] ? categories[i] : "(NULL)");
            return fmi2Error;
        }
    }
    inst->logging_on = on;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    PyGILState_STATE gil;
    fmi2Status refused;
    Instance *inst = enter(c, "fmi2SetupExperiment", HOSMC_INSTANTIATED, NULL, &refused);
    if (!inst) return refused;
    if (!isfinite(start) || (stop_defined && !(stop >= start)) || (tol_defined && !(tol > 0.0))) {
        say(inst, fmi2Error, "%s: fmi2SetupExperiment: refused: startTime %g must be finite, stopTime %g (if defined) "
            "at least startTime, tolerance %g (if defined) positive", inst->name, start, stop, tol);
        return fmi2Error;
    }
    gil = py.ensure();
    inst->time = start;
    inst->time_known = 1;
    int status = invoke(inst, "setup_experiment", tuple_of(3, tol_defined ? py.float_from(tol) : none_ref(),
                                                           py.float_from(start), stop_defined ? py.float_from(stop) : none_ref()), NULL);
    LEAVE(gil, settle(inst, status, 0));
}

/* A call that is one adapter method and, when it succeeds, a move to `next_state`. */
static fmi2Status transition(fmi2Component c, const char *function, int allowed, const char *method, int next_state) {
    PyGILState_STATE gil;
    fmi2Status refused;
    Instance *inst = enter(c, function, allowed, &gil, &refused);
    if (!inst) return refused;
    LEAVE(gil, settle(inst, invoke(inst, method, NULL, NULL), next_state));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return transition(c, "fmi2EnterInitializationMode", HOSMC_INSTANTIATED, "enter_initialization_mode",
                      HOSMC_INITIALIZATION_MODE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return transition(c, "fmi2ExitInitializationMode", HOSMC_INITIALIZATION_MODE, "exit_initialization_mode",
                      HOSMC_STEP_COMPLETE);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return transition(c, "fmi2Terminate", HOSMC_STEP_COMPLETE | HOSMC_STEP_FAILED, "terminate", HOSMC_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) {
    PyGILState_STATE gil;
    fmi2Status refused;
    Instance *inst = enter(c, "fmi2Reset", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    unbind(inst);
    int status = invoke(inst, "reset", NULL, NULL);
    if (status <= fmi2Warning) {
        bind(inst);
        inst->time_known = 0;
    }
    LEAVE(gil, settle(inst, status, HOSMC_INSTANTIATED));
}

/* fmi2Get* and fmi2Set* through the adapter. kind: 0 Real, 1 Integer, 2 Boolean, 3 String */
static fmi2Status get_values(Instance *inst, int kind, const fmi2ValueReference vr[], size_t n, void *values) {
    PyObject *vrs = py.tuple_new((Py_ssize_t)n), *payload = NULL;
    for (size_t i = 0; i < n; i++) py.tuple_set(vrs, (Py_ssize_t)i, py.long_from_unsigned(vr[i]));
    int status = invoke(inst, "get", tuple_of(2, py.long_from_long(kind), vrs), &payload);
    if (status <= fmi2Warning && payload && py.tuple_size(payload) == (Py_ssize_t)n) {
        for (size_t i = 0; i < n; i++) {
            PyObject *v = py.tuple_get(payload, (Py_ssize_t)i);
            if (kind == 0) ((fmi2Real *)values)[i] = py.float_as(v);
            else if (kind == 1) ((fmi2Integer *)values)[i] = (fmi2Integer)py.long_as_long(v);
            else if (kind == 2) ((fmi2Boolean *)values)[i] = py.is_true(v) ? fmi2True : fmi2False;
            else ((fmi2String *)values)[i] = py.str_as(v); /* valid while the slave keeps the string */
        }
        if (py.occurred()) { py.clear(); status = fmi2Error; }
    } else if (status <= fmi2Warning) {
        status = fmi2Error;
    }
    if (payload) py.decref(payload);
    return (fmi2Status)(status == HOSMC_REFUSED ? fmi2Error : status); /* a failed read changes no state */
}

static fmi2Status set_values(Instance *inst, int kind, const fmi2ValueReference vr[], size_t n, const void *values) {
    PyObject *vrs = py.tuple_new((Py_ssize_t)n), *items = py.tuple_new((Py_ssize_t)n);
    for (size_t i = 0; i < n; i++) {
        py.tuple_set(vrs, (Py_ssize_t)i, py.long_from_unsigned(vr[i]));
        PyObject *v;
        if (kind == 0) v = py.float_from(((const fmi2Real *)values)[i]);
        else if (kind == 1) v = py.long_from_long(((const fmi2Integer *)values)[i]);
        else if (kind == 2) v = py.bool_from(((const fmi2Boolean *)values)[i]);
        else v = ((const fmi2String *)values)[i] ? py.str_from(((const fmi2String *)values)[i]) : none_ref();
        py.tuple_set(items, (Py_ssize_t)i, v);
    }
    int status = invoke(inst, "set", tuple_of(4, py.long_from_long(kind), vrs, items, py.long_from_long(inst->state)), NULL);
    return settle(inst, status, 0);
}

#define CHECK_ARRAYS(function)                                                                     \
    if (n > 0 && (!vr || !v)) {                                                                    \
        say(inst, fmi2Error, "%s: " function ": NULL value reference or value array", inst->name); \
        return fmi2Error;                                                                          \
    }                                                                                              \
    if (n == 0) return fmi2OK;

/* fmi2GetX / fmi2SetX of the types that always go through the adapter */
#define VALUE_FUNCTION(DIR, NAME, QUALIFIED_TYPE, KIND, MASK, CALL)                                        \
    fmi2Status fmi2##DIR##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n, QUALIFIED_TYPE v[]) { \
        fmi2Status refused;                                                                                \
        PyGILState_STATE gil;                                                                              \
        Instance *inst = enter(c, "fmi2" #DIR #NAME, MASK, NULL, &refused);                                \
        if (!inst) return refused;                                                                         \
        CHECK_ARRAYS("fmi2" #DIR #NAME)                                                                    \
        gil = py.ensure();                                                                                 \
        LEAVE(gil, CALL(inst, KIND, vr, n, v));                                                            \
    }

/* Real and Boolean outputs and inputs of a bound slave are served from its buffers, without Python. */
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2GetReal", MAY_GET, NULL, &refused);
    if (!inst) return refused;
    CHECK_ARRAYS("fmi2GetReal")
    if (bound(inst, vr, n, HOSMC_KIND_REAL, 0)) {
        for (size_t i = 0; i < n; i++) v[i] = *(const double *)inst->slots[vr[i]].address;
        return fmi2OK;
    }
    gil = py.ensure();
    LEAVE(gil, get_values(inst, 0, vr, n, v));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2GetBoolean", MAY_GET, NULL, &refused);
    if (!inst) return refused;
    CHECK_ARRAYS("fmi2GetBoolean")
    if (bound(inst, vr, n, HOSMC_KIND_BOOLEAN, 0)) {
        for (size_t i = 0; i < n; i++) v[i] = *(const int *)inst->slots[vr[i]].address ? fmi2True : fmi2False;
        return fmi2OK;
    }
    gil = py.ensure();
    LEAVE(gil, get_values(inst, 2, vr, n, v));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2SetReal", MAY_SET, NULL, &refused);
    if (!inst) return refused;
    CHECK_ARRAYS("fmi2SetReal")
    if (bound(inst, vr, n, HOSMC_KIND_REAL, 1)) { /* inputs: checked by the slave's step */
        for (size_t i = 0; i < n; i++) *(double *)inst->slots[vr[i]].address = v[i];
        return fmi2OK;
    }
    gil = py.ensure();
    LEAVE(gil, set_values(inst, 0, vr, n, v));
}

VALUE_FUNCTION(Get, Integer, fmi2Integer, 1, MAY_GET, get_values)
VALUE_FUNCTION(Get, String, fmi2String, 3, MAY_GET, get_values)
VALUE_FUNCTION(Set, Integer, const fmi2Integer, 1, MAY_SET, set_values)
VALUE_FUNCTION(Set, Boolean, const fmi2Boolean, 2, MAY_SET, set_values)
VALUE_FUNCTION(Set, String, const fmi2String, 3, MAY_SET, set_values)

/* ---- stepping ----------------------------------------------------------------------------------- */

static fmi2Status direct_step(Instance *inst, fmi2Real t, fmi2Real h) {
    PyObject *args[2] = {py.float_from(t), py.float_from(h)}; /* no tuple: the hot path */
    PyObject *result = args[0] && args[1] ? py.vectorcall(inst->step, args, 2, NULL) : NULL;
    long code = result ? py.long_as_long(result) : HOSMC_STEP_RAISED;
    if (result) py.decref(result);
    for (int i = 0; i < 2; i++) if (args[i]) py.decref(args[i]);
    if (py.occurred()) { /* the step lets no Exception out; a BaseException (SystemExit, say) ends here */
        char text[MESSAGE_SIZE];
        exception_text(text, sizeof text);
        say(inst, fmi2Error, "%s: fmi2DoStep at t = %.17g s: %s", inst->name, t, text);
        code = HOSMC_STEP_RAISED;
    }
    int status = fmi2OK;
    if (code & HOSMC_STEP_LOGGED) status = invoke(inst, "drain", NULL, NULL);
    if (code & HOSMC_STEP_RAISED) status = fmi2Error;
    else if ((code & HOSMC_STEP_REFUSED) && status < fmi2Discard) status = fmi2Discard;
    return (fmi2Status)status;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2DoStep", HOSMC_STEP_COMPLETE, NULL, &refused);
    if (!inst) return refused;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        say(inst, fmi2Error, "%s: fmi2DoStep refused: currentCommunicationPoint %.17g must be finite and "
            "communicationStepSize %.17g finite and positive (FMI 2.0, 4.2.2)", inst->name, t, h);
        return fmi2Error;
    }
    if (inst->time_known && t < inst->time - 1e-9 * fmax(1.0, fabs(inst->time))) {
        say(inst, fmi2Error, "%s: fmi2DoStep refused: currentCommunicationPoint %.17g s is before the end of the "
            "last step, %.17g s (restore an FMU state to go back in time)", inst->name, t, inst->time);
        return fmi2Error;
    }
    gil = py.ensure();
    int status = inst->step ? direct_step(inst, t, h)
                            : invoke(inst, "do_step", tuple_of(2, py.float_from(t), py.float_from(h)), NULL);
    if (status <= fmi2Warning) {
        inst->time = t + h;
        inst->time_known = 1;
    }
    LEAVE(gil, settle(inst, status, status == fmi2Discard ? HOSMC_STEP_FAILED : HOSMC_STEP_COMPLETE));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = lookup(c, "fmi2CancelStep");
    if (!inst) return fmi2Error;
    say(inst, fmi2Error, "%s: fmi2CancelStep: this FMU never returns fmi2Pending, so there is no step to cancel "
        "(state %s)", inst->name, state_name(inst->state));
    return fmi2Error;
}

/* A status this FMU does not define: an error naming the call (in a state where the call is allowed). */
static fmi2Status undefined_status(fmi2Component c, const char *function, int kind, const char *why) {
    fmi2Status refused;
    Instance *inst = enter(c, function, MAY_STATUS, NULL, &refused);
    if (!inst) return refused;
    say(inst, fmi2Error, "%s: %s(%d): %s", inst->name, function, kind, why);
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
                              const void *value, fmi2Status *status) {
    Instance *inst = enter(c, function, MAY_STATUS, NULL, status);
    if (inst && (kind != defined || !value)) {
        say(inst, fmi2Error, "%s: %s: only %s is defined (with a non-NULL value pointer)", inst->name, function, name);
        *status = fmi2Error;
        return NULL;
    }
    return inst;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    fmi2Status refused;
    Instance *inst = status_query(c, "fmi2GetRealStatus", (int)k, fmi2LastSuccessfulTime, "fmi2LastSuccessfulTime",
                                  v, &refused);
    if (!inst) return refused;
    *v = inst->time_known ? inst->time : NAN;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)v;
    return undefined_status(c, "fmi2GetIntegerStatus", (int)k, "no integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    fmi2Status refused;
    Instance *inst = status_query(c, "fmi2GetBooleanStatus", (int)k, fmi2Terminated, "fmi2Terminated", v, &refused);
    if (!inst) return refused;
    *v = fmi2False; /* the slave never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)v;
    return undefined_status(c, "fmi2GetStringStatus", (int)k, "there is no pending status");
}

/* ---- FMU states --------------------------------------------------------------------------------- */

static FmuState *own_state(Instance *inst, fmi2FMUstate s, const char *function) {
    for (FmuState *i = inst->states; i; i = i->next)
        if ((fmi2FMUstate)i == s) return i;
    say(inst, fmi2Error, "%s: %s: the FMU state %p was not made by this instance (or was freed)", inst->name,
        function, s);
    return NULL;
}

static FmuState *new_state(Instance *inst, PyObject *object, double time, int time_known) {
    FmuState *s = (FmuState *)calloc(1, sizeof(FmuState));
    s->owner = inst;
    s->object = object;
    s->time = time;
    s->time_known = time_known;
    s->next = inst->states;
    inst->states = s;
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2GetFMUstate", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    if (!s) { say(inst, fmi2Error, "%s: fmi2GetFMUstate: NULL state pointer", inst->name); LEAVE(gil, fmi2Error); }
    FmuState *existing = *s ? own_state(inst, *s, "fmi2GetFMUstate") : NULL;
    if (*s && !existing) LEAVE(gil, fmi2Error);
    PyObject *object = NULL;
    int status = invoke(inst, "get_state", NULL, &object);
    if (status > fmi2Warning) {
        if (object) py.decref(object);
        LEAVE(gil, fmi2Error); /* nothing changed: the instance's state stays */
    }
    if (existing) { /* the standard: a non-NULL *s is overwritten with the current state */
        py.decref(existing->object);
        existing->object = object;
        existing->time = inst->time;
        existing->time_known = inst->time_known;
    } else {
        *s = (fmi2FMUstate)new_state(inst, object, inst->time, inst->time_known);
    }
    LEAVE(gil, (fmi2Status)status);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2SetFMUstate", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, "fmi2SetFMUstate");
    if (!state) LEAVE(gil, fmi2Error);
    py.incref(state->object);
    int status = invoke(inst, "set_state", tuple_of(1, state->object), NULL);
    if (status <= fmi2Warning) {
        inst->time = state->time;
        inst->time_known = state->time_known;
        if (inst->state == HOSMC_ERROR || inst->state == HOSMC_STEP_FAILED) inst->state = HOSMC_STEP_COMPLETE;
        LEAVE(gil, (fmi2Status)status);
    }
    LEAVE(gil, fmi2Error); /* a refused state leaves the instance as it was (the slave keeps its state) */
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2FreeFMUstate", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    if (!s || !*s) LEAVE(gil, fmi2OK); /* freeing NULL is allowed */
    if (!own_state(inst, *s, "fmi2FreeFMUstate")) LEAVE(gil, fmi2Error);
    for (FmuState **p = &inst->states; *p; p = &(*p)->next) {
        if ((fmi2FMUstate)*p == *s) {
            FmuState *gone = *p;
            *p = gone->next;
            py.decref(gone->object);
            free(gone);
            break;
        }
    }
    *s = NULL;
    LEAVE(gil, fmi2OK);
}

/* The serialized bytes of a state (a new reference), or NULL after a message */
static PyObject *serialized(Instance *inst, FmuState *state) {
    PyObject *data = NULL;
    py.incref(state->object);
    int status = invoke(inst, "serialize", tuple_of(1, state->object), &data);
    if (status > fmi2Warning || !data || data == py.none) {
        if (data) py.decref(data);
        return NULL;
    }
    return data;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2SerializedFMUstateSize", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, "fmi2SerializedFMUstateSize");
    PyObject *data = state && size ? serialized(inst, state) : NULL;
    char *bytes;
    Py_ssize_t length;
    if (!data || py.bytes_as(data, &bytes, &length) != 0) {
        if (data) py.decref(data);
        if (py.occurred()) py.clear();
        if (!size) say(inst, fmi2Error, "%s: fmi2SerializedFMUstateSize: NULL size pointer", inst->name);
        LEAVE(gil, fmi2Error);
    }
    *size = (size_t)length;
    py.decref(data);
    LEAVE(gil, fmi2OK);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2SerializeFMUstate", ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, "fmi2SerializeFMUstate");
    PyObject *data = state ? serialized(inst, state) : NULL;
    char *bytes;
    Py_ssize_t length;
    if (!data || py.bytes_as(data, &bytes, &length) != 0) {
        if (data) py.decref(data);
        if (py.occurred()) py.clear();
        LEAVE(gil, fmi2Error);
    }
    fmi2Status status = fmi2OK;
    if (!out || size != (size_t)length) {
        say(inst, fmi2Error, "%s: fmi2SerializeFMUstate: the buffer holds %zu bytes, the state %zd (ask "
            "fmi2SerializedFMUstateSize first); nothing was written", inst->name, size, length);
        status = fmi2Error;
    } else {
        memcpy(out, bytes, (size_t)length);
    }
    py.decref(data);
    LEAVE(gil, status);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *s) {
    fmi2Status refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, "fmi2DeSerializeFMUstate", ALL_BUT_FATAL, NULL, &refused);
    if (!inst) return refused;
    if (!in || !s || size == 0 || size > HOSMC_MAX_STATE_BYTES) {
        say(inst, fmi2Error, "%s: fmi2DeSerializeFMUstate: refused a state of %zu bytes (it must be 1 to %u bytes, "
            "with non-NULL pointers); the instance is unchanged", inst->name, size, HOSMC_MAX_STATE_BYTES);
        return fmi2Error;
    }
    gil = py.ensure();
    PyObject *object = NULL;
    int status = invoke(inst, "deserialize", tuple_of(1, py.bytes_from((const char *)in, (Py_ssize_t)size)), &object);
    if (status > fmi2Warning || !object) {
        if (object) py.decref(object);
        LEAVE(gil, fmi2Error); /* refused: the instance is as it was */
    }
    *s = (fmi2FMUstate)new_state(inst, object, 0.0, 0);
    LEAVE(gil, (fmi2Status)status);
}

/* ---- what this FMU does not provide ------------------------------------------------------------- */

static fmi2Status not_provided(fmi2Component c, const char *function, const char *why) {
    Instance *inst = lookup(c, function);
    if (!inst) return fmi2Error;
    say(inst, fmi2Error, "%s: %s is not provided by this FMU (%s)", inst->name, function, why);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return not_provided(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative is false");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return not_provided(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr, (void)n, (void)order, (void)v;
    return not_provided(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder is 0");
}
