/*
 * The Python host: the interpreter a Python FMU's binary runs its slave in. The host's own when the host is
 * Python, else one found in a documented order (docs/internals.md, "Where Python comes from"), started once per
 * process and finalized once at exit; every call takes the GIL with PyGILState_Ensure, so instances may be
 * created, stepped and freed in any thread. The Python C API is resolved at run time from the process: the
 * binary links only libdl and libpthread.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "python_api.h"

extern char **environ;

struct PythonApi py;
static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER; /* finding and starting the interpreter */
static int python_ready = 0;      /* py is resolved and an interpreter runs */
static int started_python = 0;    /* this library started it: it finalizes it at exit */
static pthread_t python_thread;   /* the thread that started it: Python's main thread */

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

int hosmc_python_ensure(const char *resources, char *error, size_t size) {
    pthread_mutex_lock(&python_lock);
    int ready = ensure_python(resources, error, size);
    pthread_mutex_unlock(&python_lock);
    return ready;
}
