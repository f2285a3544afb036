/*
 * The hosmc FMU binary's core, shared by the FMI 2.0 and FMI 3.0 fronts (hosmc_core.h says what each owns).
 *
 * It drives a pythonfmu slave through pythonfmu's Python API, by way of fmu_common/adapter.py (the half that
 * knows the variables). This half owns:
 *   - the interpreter: the host's own when the host is Python, else one found in a documented order
 *     (docs/internals.md, "Where Python comes from"), started once per process and finalized once at exit; every call
 *     takes the GIL with PyGILState_Ensure, so instances may be created, stepped and freed in any thread;
 *   - a registry of live instances (a freed or foreign pointer is an error, not a crash) and of FMU states;
 *   - the state machine's mechanics: a call in a state where it is not allowed answers an error naming the
 *     call and the state; an error from the model moves the instance to the front's error state;
 *   - the direct binding (hosmc_binding.h): inputs and outputs held in the slave's buffers, read and written
 *     without Python, and the slave's step called without the adapter.
 * It links only libdl and libpthread: the Python C API is resolved at run time from the process.
 *
 * Build-time definitions: HOSMC_MODEL_IDENTIFIER, HOSMC_GUID, HOSMC_SLAVE_MODULE, HOSMC_SLAVE_CLASS; and
 * HOSMC_NO_BINDING for the benchmarks' ablation build (no direct binding).
 */
#define _GNU_SOURCE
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
#include <strings.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "hosmc_core.h"

extern char **environ;

struct PythonApi py;
static pthread_mutex_t global_lock = PTHREAD_MUTEX_INITIALIZER; /* the registry; never held while waiting for
                                                                   the GIL or for python_lock */
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER; /* finding and starting the interpreter */
static int python_ready = 0;      /* py is resolved and an interpreter runs */
static int started_python = 0;    /* this library started it: it finalizes it at exit */
static pthread_t python_thread;   /* the thread that started it: Python's main thread */
static PyObject *slave_class, *open_instance; /* from the slave module, once per process */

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

/* To the host's logger; errors always (FMI 3.0, 2.2.4: error logging is on whatever the settings). The FMI 2.0
 * logger takes a format string: every '%' of the text is doubled, so no host formats our text. */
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
    size_t length = strlen(text), j = 0;
    char *escaped = (char *)malloc(2 * length + 1);
    if (!escaped) return;
    for (size_t i = 0; i < length; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    host->logger2(host->environment, name ? name : "", status, category, escaped);
    free(escaped);
}

void say(Instance *inst, int status, const char *format, ...) {
    char text[MESSAGE_SIZE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    hosmc_deliver(&inst->host, inst->name, status, category_of(status), text, inst->logging_on);
}

/* ---- the registry of live instances ------------------------------------------------------------- */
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
Instance *lookup(void *c, const char *function) {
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
    RESOLVE(long_as_long, "PyLong_AsLong") RESOLVE(long_from_long_long, "PyLong_FromLongLong")
    RESOLVE(long_as_long_long, "PyLong_AsLongLong") RESOLVE(float_from, "PyFloat_FromDouble")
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
        if (WIFSIGNALED(status))
            snprintf(why, size, "it did not answer (killed by signal %d, %s)", WTERMSIG(status),
                     strsignal(WTERMSIG(status)));
        else if (WIFEXITED(status) && WEXITSTATUS(status) == 127)
            snprintf(why, size, "it did not answer (exit code 127: it cannot be run, or a library it needs is "
                                "missing)");
        else if (WIFEXITED(status))
            snprintf(why, size, "it did not answer (exit code %d)", WEXITSTATUS(status));
        else
            snprintf(why, size, "it did not answer (it was stopped)");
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

/* Join the process's interpreter, or find one and start it (docs/internals.md, "Where Python comes from"). */
static int ensure_python(const char *resources, char *error, size_t size) {
    if (python_ready) return 1;
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (initialized && initialized()) { /* a Python host, or another hosmc FMU started it */
        if (!resolve_python(error, size)) return 0;
        python_ready = 1;
        return 1;
    }
    char candidates[3][4096], tried[3 * (4096 + 4352 + 64)] = "";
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
        say(inst, ST_ERROR, "%s: %s: %s", inst->name, function, text);
        if (result) py.decref(result);
        return ST_ERROR;
    }
    int status = (int)py.long_as_long(py.tuple_get(result, 0));
    PyObject *messages = py.tuple_get(result, 2);
    Py_ssize_t count = py.tuple_size(messages);
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *m = py.tuple_get(messages, i);
        const char *category = py.str_as(py.tuple_get(m, 1)), *text = py.str_as(py.tuple_get(m, 2));
        if (text) hosmc_deliver(&inst->host, inst->name, (int)py.long_as_long(py.tuple_get(m, 0)), category, text,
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
int invoke(Instance *inst, const char *method, PyObject *args, PyObject **payload) {
    PyObject *bound = py.getattr(inst->adapter, method), *result = NULL;
    if (bound) result = py.call(bound, args);
    if (bound) py.decref(bound);
    if (args) py.decref(args);
    return take_result(inst, result, payload, method);
}

PyObject *tuple_of(int count, ...) { /* steals every item */
    PyObject *t = py.tuple_new(count);
    va_list items;
    va_start(items, count);
    for (int i = 0; i < count; i++) py.tuple_set(t, i, va_arg(items, PyObject *));
    va_end(items);
    return t;
}

PyObject *none_ref(void) {
    py.incref(py.none);
    return py.none;
}

/* ---- the direct binding ------------------------------------------------------------------------- */

void unbind(Instance *inst) {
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
void bind(Instance *inst) {
#ifdef HOSMC_NO_BINDING /* the ablation build: every call through the adapter */
    (void)inst;
    return;
#endif
    PyObject *binding = NULL;
    if (invoke(inst, "binding", NULL, &binding) > ST_WARNING || !binding || binding == py.none) goto done;
    if (py.tuple_size(binding) != 4 || py.long_as_long(py.tuple_get(binding, 0)) != HOSMC_BINDING_VERSION) {
        say(inst, ST_WARNING, "%s: the slave's binding is not version %d: every call goes through Python",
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
    say(inst, ST_WARNING, "%s: the slave's binding is malformed: every call goes through Python", inst->name);
    unbind(inst);
done:
    if (binding) py.decref(binding);
}

int bound(const Instance *inst, const unsigned vr[], size_t n, int kind, int write) {
    if (!inst->slots || !vr) return 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= inst->slot_count) return 0;
        const Slot *slot = &inst->slots[vr[i]];
        if (slot->kind != kind + 1 || (write && !slot->writable)) return 0;
    }
    return 1;
}

/* ---- stepping ----------------------------------------------------------------------------------- */

static int direct_step(Instance *inst, double t, double h) {
    PyObject *args[2] = {py.float_from(t), py.float_from(h)}; /* no tuple: the hot path */
    PyObject *result = args[0] && args[1] ? py.vectorcall(inst->step, args, 2, NULL) : NULL;
    long code = result ? py.long_as_long(result) : HOSMC_STEP_RAISED;
    if (result) py.decref(result);
    for (int i = 0; i < 2; i++) if (args[i]) py.decref(args[i]);
    if (py.occurred()) { /* the step lets no Exception out; a BaseException (SystemExit, say) ends here */
        char text[MESSAGE_SIZE];
        exception_text(text, sizeof text);
        say(inst, ST_ERROR, "%s: %sDoStep at t = %.17g s: %s", inst->name, inst->front->prefix, t, text);
        code = HOSMC_STEP_RAISED;
    }
    int status = ST_OK;
    if (code & HOSMC_STEP_LOGGED) status = invoke(inst, "drain", NULL, NULL);
    if (code & HOSMC_STEP_RAISED) status = ST_ERROR;
    else if ((code & HOSMC_STEP_REFUSED) && status < ST_DISCARD) status = ST_DISCARD;
    return (int)status;
}

/* ---- FMU states --------------------------------------------------------------------------------- */

static FmuState *own_state(Instance *inst, void *s, const char *function) {
    for (FmuState *i = inst->states; i; i = i->next)
        if ((void *)i == s) return i;
    say(inst, ST_ERROR, "%s: %s: the FMU state %p was not made by this instance (or was freed)", inst->name,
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

static PyObject *serialized(Instance *inst, FmuState *state) {
    PyObject *data = NULL;
    py.incref(state->object);
    int status = invoke(inst, "serialize", tuple_of(1, state->object), &data);
    if (status > ST_WARNING || !data || data == py.none) {
        if (data) py.decref(data);
        return NULL;
    }
    return data;
}
/* ---- the state machine -------------------------------------------------------------------------- */

/* Enter a call: the instance, the interpreter alive, the state allowed; the GIL taken when `gil` is given.
 * On refusal *status says what to return. */
Instance *enter(void *c, const char *function, int allowed, PyGILState_STATE *gil, int *status) {
    Instance *inst = lookup(c, function);
    *status = ST_ERROR;
    if (!inst) return NULL;
    if (!py.is_initialized() || (py.is_finalizing && py.is_finalizing())) {
        say(inst, ST_FATAL, "%s: %s: the Python interpreter is gone (the host finalized it)", inst->name, function);
        inst->state = HOSMC_FATAL;
        *status = ST_FATAL;
        return NULL;
    }
    if (!(inst->state & allowed)) {
        say(inst, ST_ERROR, "%s: %s is not allowed in state %s (%s)%s", inst->name, function,
            inst->front->state_name(inst->state), inst->front->rules,
            inst->state == inst->front->error_state ? inst->front->after_error : "");
        *status = inst->state == HOSMC_FATAL ? ST_FATAL : ST_ERROR;
        return NULL;
    }
    if (gil) *gil = py.ensure();
    return inst;
}

/* What a status from the model does to the state; HOSMC_REFUSED leaves it as it was. */
int settle(Instance *inst, int status, int next_state) {
    if (status == HOSMC_REFUSED) return ST_ERROR;
    if (status >= ST_FATAL) inst->state = HOSMC_FATAL;
    else if (status >= ST_ERROR) inst->state = inst->front->error_state;
    else if (next_state) inst->state = next_state;
    return status;
}

/* ---- the resource location ---------------------------------------------------------------------------------- */
static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The local folder of a file URI (RFC 8089): file:/p, file:///p, file://localhost/p; a plain absolute path
 * is taken as it is. Percent-encoded octets are decoded; 0 with a reason when it is not a local folder. */
int resource_folder(const char *uri, const char *argument, char *out, size_t size, char *why,
                    size_t why_size) {
    if (!uri || !*uri) { snprintf(why, why_size, "no %s was given", argument); return 0; }
    const char *p = uri;
    if (strncasecmp(p, "file:", 5) == 0) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost */
            p += 2;
            const char *end = strchr(p, '/');
            size_t authority = end ? (size_t)(end - p) : strlen(p);
            if (authority != 0 && !(authority == 9 && strncasecmp(p, "localhost", 9) == 0)) {
                snprintf(why, why_size, "the %s %s names the host '%.*s': only local files are supported",
                         argument, uri, (int)authority, p);
                return 0;
            }
            p += authority;
        }
    } else if (uri[0] != '/') {
        snprintf(why, why_size, "the %s %s is neither a file URI nor an absolute path", argument, uri);
        return 0;
    }
    if (*p != '/') { snprintf(why, why_size, "the %s %s has no absolute path", argument, uri); return 0; }
    size_t j = 0;
    int is_uri = p != uri;
    for (; *p && j + 1 < size; p++) {
        if (is_uri && *p == '%') {
            int hi = hex_value(p[1]), lo = hi < 0 ? -1 : hex_value(p[2]);
            if (lo < 0) { snprintf(why, why_size, "the %s %s has a malformed %%-escape", argument, uri); return 0; }
            char decoded = (char)(hi * 16 + lo);
            if (!decoded) { snprintf(why, why_size, "the %s %s encodes a NUL byte", argument, uri); return 0; }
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
    return check_resources(out, uri, why, why_size);
}

void enter_error_state(void *c, int status) {
    pthread_mutex_lock(&global_lock);
    Instance *inst = is_live((Instance *)c) ? (Instance *)c : NULL;
    if (inst && inst->state != HOSMC_FATAL) inst->state = status >= ST_FATAL ? HOSMC_FATAL : inst->front->error_state;
    pthread_mutex_unlock(&global_lock);
}

/* ---- resources and the slave module ------------------------------------------------------------- */

int check_resources(const char *folder, const char *origin, char *why, size_t size) {
    struct stat info;
    char module[4400];
    if (stat(folder, &info) != 0 || !S_ISDIR(info.st_mode)) {
        snprintf(why, size, "the resources folder %s (from %s) does not exist", folder, origin);
        return 0;
    }
    snprintf(module, sizeof module, "%s/%s.py", folder, HOSMC_SLAVE_MODULE);
    if (stat(module, &info) != 0) {
        snprintf(why, size, "the resources folder %s lacks the slave module %s.py", folder, HOSMC_SLAVE_MODULE);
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

/* ---- instances ---------------------------------------------------------------------------------- */

/* The FMI 3.0 front's values per value reference (arrays), from the adapter; none for FMI 2.0. */
static int take_extents(Instance *inst) {
    PyObject *extents = NULL;
    int status = invoke(inst, "extents", NULL, &extents);
    if (status > ST_WARNING || !extents) {
        if (extents) py.decref(extents);
        return 0;
    }
    Py_ssize_t count = py.tuple_size(extents);
    inst->extent = (unsigned *)calloc(count > 0 ? (size_t)count : 1, sizeof(unsigned));
    inst->extent_count = count > 0 ? (size_t)count : 0;
    for (Py_ssize_t i = 0; i < count; i++) inst->extent[i] = (unsigned)py.long_as_long(py.tuple_get(extents, i));
    py.decref(extents);
    if (py.occurred()) { py.clear(); return 0; }
    return 1;
}

Instance *open_instance_core(const Front *front, const Host *host, const char *name, const char *folder, int visible,
                             int logging_on) {
    char error[16384];
    pthread_mutex_lock(&python_lock);
    int ready = ensure_python(folder, error, sizeof error);
    pthread_mutex_unlock(&python_lock);
    if (!ready) {
        char text[16384 + 256];
        snprintf(text, sizeof text, "%s: %sInstantiate%s: %s", name, front->prefix,
                 front->version == 3 ? "CoSimulation" : "", error);
        hosmc_deliver(host, name, ST_ERROR, "logStatusError", text, 1);
        return NULL;
    }
    Instance *inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->front = front;
    inst->name = strdup(name);
    inst->host = *host;
    inst->logging_on = logging_on;
    inst->state = HOSMC_INSTANTIATED;
    PyGILState_STATE gil = py.ensure();
    int imported = import_slave(folder, error, sizeof error); /* under the GIL alone: an import may release it */
    PyObject *adapter = NULL;
    int status = ST_ERROR;
    if (imported) {
        PyObject *result = py.call(open_instance, tuple_of(5, (py.incref(slave_class), slave_class), py.str_from(name),
                                                            py.str_from_fs(folder), py.bool_from(visible),
                                                            py.long_from_long(front->version)));
        status = take_result(inst, result, &adapter, "instantiate");
    } else {
        say(inst, ST_ERROR, "%s: %sInstantiate: %s", name, front->prefix, error);
    }
    if (status <= ST_WARNING && adapter && adapter != py.none) {
        inst->adapter = adapter;
        if (front->version == 3 && !take_extents(inst)) {
            say(inst, ST_ERROR, "%s: fmi3InstantiateCoSimulation: the adapter gave no array extents", name);
            status = ST_ERROR;
        }
    }
    if (status > ST_WARNING || !adapter || adapter == py.none) {
        if (adapter) py.decref(adapter);
        py.release(gil);
        free(inst->extent);
        free(inst->name);
        free(inst);
        return NULL;
    }
    bind(inst);
    py.release(gil);
    pthread_mutex_lock(&global_lock);
    inst->next = live;
    live = inst;
    pthread_mutex_unlock(&global_lock);
    return inst;
}

static void free_states(Instance *inst) {
    for (FmuState *s = inst->states, *next; s; s = next) {
        next = s->next;
        if (s->object) py.decref(s->object);
        free(s);
    }
    inst->states = NULL;
}

void free_instance_core(void *c, const char *function) {
    if (!c) return; /* like free(NULL) */
    Instance *inst = lookup(c, function);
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
    free(inst->extent);
    inst->extent = NULL;
    free(inst->name);
    inst->name = NULL;
    free(oldest);
}

int set_debug_logging_core(void *c, const char *function, int on, size_t n, const char *const categories[]) {
    int refused;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, NULL, &refused);
    if (!inst) return refused;
    static const char *known[] = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll"};
    for (size_t i = 0; i < n; i++) {
        int found = 0;
        for (size_t k = 0; categories && categories[i] && k < sizeof known / sizeof *known; k++)
            found |= !strcmp(categories[i], known[k]);
        if (!found) {
            say(inst, ST_ERROR, "%s: %s: unknown log category %s (the model description lists "
                "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal and logAll)", inst->name, function,
                categories && categories[i] ? categories[i] : "(NULL)");
            return ST_ERROR;
        }
    }
    inst->logging_on = on;
    return ST_OK;
}

/* A call that is one adapter method and, when it succeeds, a move to `next_state`. */
int transition(void *c, const char *function, int allowed, const char *method, int next_state) {
    PyGILState_STATE gil;
    int refused;
    Instance *inst = enter(c, function, allowed, &gil, &refused);
    if (!inst) return refused;
    LEAVE(gil, settle(inst, invoke(inst, method, NULL, NULL), next_state));
}

int reset_core(void *c, const char *function) {
    PyGILState_STATE gil;
    int refused;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    unbind(inst);
    int status = invoke(inst, "reset", NULL, NULL);
    if (status <= ST_WARNING) {
        bind(inst);
        inst->time_known = 0;
    }
    LEAVE(gil, settle(inst, status, HOSMC_INSTANTIATED));
}

/* ---- values through the adapter ----------------------------------------------------------------- */

/* The adapter's get of `kind` (adapter.KINDS), written as `ctype`; a failed read changes no state. */
int adapter_get(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values) {
    PyObject *vrs = py.tuple_new((Py_ssize_t)n), *payload = NULL;
    for (size_t i = 0; i < n; i++) py.tuple_set(vrs, (Py_ssize_t)i, py.long_from_unsigned(vr[i]));
    int status = invoke(inst, "get", tuple_of(2, py.long_from_long(kind), vrs), &payload);
    if (status <= ST_WARNING && payload && py.tuple_size(payload) == (Py_ssize_t)n) {
        for (size_t i = 0; i < n; i++) {
            PyObject *v = py.tuple_get(payload, (Py_ssize_t)i);
            switch (ctype) {
            case C_DOUBLE: ((double *)values)[i] = py.float_as(v); break;
            case C_INT32: ((int32_t *)values)[i] = (int32_t)py.long_as_long(v); break;
            case C_INT64: ((int64_t *)values)[i] = (int64_t)py.long_as_long_long(v); break;
            case C_INT_BOOLEAN: ((int *)values)[i] = py.is_true(v) ? 1 : 0; break;
            case C_BOOL: ((unsigned char *)values)[i] = py.is_true(v) ? 1 : 0; break; /* fmi3Boolean is a C bool */
            default: ((const char **)values)[i] = py.str_as(v); /* valid while the slave keeps the string */
            }
        }
        if (py.occurred()) { py.clear(); status = ST_ERROR; }
    } else if (status <= ST_WARNING) {
        status = ST_ERROR;
    }
    if (payload) py.decref(payload);
    return status == HOSMC_REFUSED ? ST_ERROR : status;
}

int adapter_set(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values) {
    PyObject *vrs = py.tuple_new((Py_ssize_t)n), *items = py.tuple_new((Py_ssize_t)n);
    for (size_t i = 0; i < n; i++) {
        py.tuple_set(vrs, (Py_ssize_t)i, py.long_from_unsigned(vr[i]));
        PyObject *v;
        switch (ctype) {
        case C_DOUBLE: v = py.float_from(((const double *)values)[i]); break;
        case C_INT32: v = py.long_from_long(((const int32_t *)values)[i]); break;
        case C_INT64: v = py.long_from_long_long(((const int64_t *)values)[i]); break;
        case C_INT_BOOLEAN: v = py.bool_from(((const int *)values)[i]); break;
        case C_BOOL: v = py.bool_from(((const unsigned char *)values)[i]); break;
        default: v = ((const char *const *)values)[i] ? py.str_from(((const char *const *)values)[i]) : none_ref();
        }
        py.tuple_set(items, (Py_ssize_t)i, v);
    }
    int status = invoke(inst, "set", tuple_of(4, py.long_from_long(kind), vrs, items, py.long_from_long(inst->state)), NULL);
    return settle(inst, status, 0);
}

/* ---- stepping ----------------------------------------------------------------------------------- */

int check_step(Instance *inst, const char *function, double t, double h) {
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        say(inst, ST_ERROR, "%s: %s refused: currentCommunicationPoint %.17g must be finite and "
            "communicationStepSize %.17g finite and positive", inst->name, function, t, h);
        return ST_ERROR;
    }
    if (inst->time_known && t < inst->time - 1e-9 * fmax(1.0, fabs(inst->time))) {
        say(inst, ST_ERROR, "%s: %s refused: currentCommunicationPoint %.17g s is before the end of the "
            "last step, %.17g s (restore an FMU state to go back in time)", inst->name, function, t, inst->time);
        return ST_ERROR;
    }
    return ST_OK;
}

/* One step of the slave (the direct one when bound); the time moves on when it succeeds. */
int step_core(Instance *inst, double t, double h) {
    int status = inst->step ? direct_step(inst, t, h)
                            : invoke(inst, "do_step", tuple_of(2, py.float_from(t), py.float_from(h)), NULL);
    if (status <= ST_WARNING) {
        inst->time = t + h;
        inst->time_known = 1;
    }
    return status;
}

/* ---- FMU states --------------------------------------------------------------------------------- */

int get_fmu_state_core(void *c, const char *function, void **s) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    if (!s) { say(inst, ST_ERROR, "%s: %s: NULL state pointer", inst->name, function); LEAVE(gil, ST_ERROR); }
    FmuState *existing = *s ? own_state(inst, *s, function) : NULL;
    if (*s && !existing) LEAVE(gil, ST_ERROR);
    PyObject *object = NULL;
    int status = invoke(inst, "get_state", NULL, &object);
    if (status > ST_WARNING) {
        if (object) py.decref(object);
        LEAVE(gil, ST_ERROR); /* nothing changed: the instance's state stays */
    }
    if (existing) { /* the standard: a non-NULL *s is overwritten with the current state */
        py.decref(existing->object);
        existing->object = object;
        existing->time = inst->time;
        existing->time_known = inst->time_known;
        existing->machine_state = inst->state;
    } else {
        FmuState *made = new_state(inst, object, inst->time, inst->time_known);
        made->machine_state = inst->state;
        *s = made;
    }
    LEAVE(gil, status);
}

/* The machine state after a restore. FMI 3.0: the one the state was taken in (an FMU state holds all that is
 * needed to go on, 2.2.6.1), Step Mode for a deserialized one (its machine state is not serialized). FMI 2.0:
 * Error and Step Failed become Step Complete, any other state stays. */
static int restored_state(const Instance *inst, const FmuState *state) {
    if (inst->front->version == 3) return state->machine_state ? state->machine_state : HOSMC_STEP_COMPLETE;
    if (inst->state == HOSMC_ERROR || inst->state == HOSMC_STEP_FAILED) return HOSMC_STEP_COMPLETE;
    return inst->state;
}

int set_fmu_state_core(void *c, const char *function, void *s) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, function);
    if (!state) LEAVE(gil, ST_ERROR);
    py.incref(state->object);
    int status = invoke(inst, "set_state", tuple_of(1, state->object), NULL);
    if (status <= ST_WARNING) {
        inst->time = state->time;
        inst->time_known = state->time_known;
        inst->state = restored_state(inst, state);
        LEAVE(gil, status);
    }
    LEAVE(gil, ST_ERROR); /* a refused state leaves the instance as it was (the slave keeps its state) */
}

int free_fmu_state_core(void *c, const char *function, void **s) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    if (!s || !*s) LEAVE(gil, ST_OK); /* freeing NULL is allowed */
    if (!own_state(inst, *s, function)) LEAVE(gil, ST_ERROR);
    for (FmuState **p = &inst->states; *p; p = &(*p)->next) {
        if ((void *)*p == *s) {
            FmuState *gone = *p;
            *p = gone->next;
            py.decref(gone->object);
            free(gone);
            break;
        }
    }
    *s = NULL;
    LEAVE(gil, ST_OK);
}

int serialized_size_core(void *c, const char *function, void *s, size_t *size) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, function);
    PyObject *data = state && size ? serialized(inst, state) : NULL;
    char *bytes;
    Py_ssize_t length;
    if (!data || py.bytes_as(data, &bytes, &length) != 0) {
        if (data) py.decref(data);
        if (py.occurred()) py.clear();
        if (!size) say(inst, ST_ERROR, "%s: %s: NULL size pointer", inst->name, function);
        LEAVE(gil, ST_ERROR);
    }
    *size = (size_t)length;
    py.decref(data);
    LEAVE(gil, ST_OK);
}

int serialize_core(void *c, const char *function, void *s, void *out, size_t size) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, &gil, &refused);
    if (!inst) return refused;
    FmuState *state = own_state(inst, s, function);
    PyObject *data = state ? serialized(inst, state) : NULL;
    char *bytes;
    Py_ssize_t length;
    if (!data || py.bytes_as(data, &bytes, &length) != 0) {
        if (data) py.decref(data);
        if (py.occurred()) py.clear();
        LEAVE(gil, ST_ERROR);
    }
    int status = ST_OK;
    if (!out) {
        say(inst, ST_ERROR, "%s: %s: the buffer is NULL (a buffer of the %zd bytes the serialized size said is "
            "needed); nothing was written", inst->name, function, length);
        status = ST_ERROR;
    } else if (size != (size_t)length) {
        say(inst, ST_ERROR, "%s: %s: the buffer given is %zu bytes and the serialized state is %zd bytes: they "
            "must be equal (ask for the serialized size first; the state may have changed since); nothing was "
            "written", inst->name, function, size, length);
        status = ST_ERROR;
    } else {
        memcpy(out, bytes, (size_t)length);
    }
    py.decref(data);
    LEAVE(gil, status);
}

int deserialize_core(void *c, const char *function, const void *in, size_t size, void **s) {
    int refused;
    PyGILState_STATE gil;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, NULL, &refused);
    if (!inst) return refused;
    if (!in || !s || size == 0 || size > HOSMC_MAX_STATE_BYTES) {
        say(inst, ST_ERROR, "%s: %s: refused a state of %zu bytes (it must be 1 to %u bytes, with non-NULL "
            "pointers); the slave is unchanged", inst->name, function, size, HOSMC_MAX_STATE_BYTES);
        return ST_ERROR;
    }
    gil = py.ensure();
    PyObject *object = NULL;
    int status = invoke(inst, "deserialize", tuple_of(1, py.bytes_from((const char *)in, (Py_ssize_t)size)), &object);
    if (status > ST_WARNING || !object) {
        if (object) py.decref(object);
        LEAVE(gil, ST_ERROR); /* refused: the instance is as it was */
    }
    *s = new_state(inst, object, 0.0, 0);
    LEAVE(gil, status);
}

/* ---- what this FMU does not provide ------------------------------------------------------------- */

/* An error naming why, in any state but Fatal (a Fatal instance answers Fatal, as to every other call). */
int not_provided(void *c, const char *function, const char *why) {
    int refused;
    Instance *inst = enter(c, function, ALL_BUT_FATAL, NULL, &refused);
    if (!inst) return refused;
    say(inst, ST_ERROR, "%s: %s is not provided by this FMU (%s)", inst->name, function, why);
    return ST_ERROR;
}
