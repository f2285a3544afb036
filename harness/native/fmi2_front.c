/*
 * hosmc FMI 2.0 front for pythonfmu binaries.
 *
 * pythonfmu's binary can only say fmi2Discard (do_step returned False) or fmi2Fatal (an exception), never
 * fmi2Error, ignores a failed exit_initialization_mode, cannot be loaded by a host that is not Python
 * (libpython is not among its dependencies) and can abort at process exit when it stays loaded
 * (../../../shared/design/fmi-notes.md). This library is the FMU's binary; it forwards every call to the
 * original pythonfmu binary (HOSMC_INNER, beside it) and adds four things:
 *   1. status: a call during which the FMU logged an error returns fmi2Error (unless it was already worse);
 *   2. a non-Python host: libpython (HOSMC_LIBPYTHON) is loaded with RTLD_GLOBAL, and the interpreter is
 *      started from the installation recorded at build time (HOSMC_PYHOME, plus HOSMC_SITE on sys.path);
 *   3. exit: when its last instance is freed, pythonfmu's interpreter state is released (its
 *      finalizePythonInterpreter, at HOSMC_FINALIZE_DELTA bytes from fmi2Instantiate, read from the ELF
 *      symbol table at build time) and the binary is closed. Without this, pythonfmu's library (which
 *      dlclose cannot unload: it has unique symbols) releases its static std::shared_ptr<PyState> twice at
 *      process exit, once in the C++ static destructor and again in that ELF destructor: a double free that
 *      aborts the process intermittently ("free(): corrupted unsorted chunks"), in every kind of host.
 *      A host that exits with instances still alive (on an error, say) gets the same release from an exit
 *      handler, registered after pythonfmu's static destructor and so run before it;
 *   4. after fmi2Fatal an instance is not called again (pythonfmu may have freed it): calls return fatal;
 *   5. direct slots: fmi2SetReal of inputs and fmi2GetReal/fmi2GetBoolean of outputs read and write the
 *      slave's C arrays themselves, without entering Python. Right after instantiation and reset, the front
 *      asks the slave for the Real at HOSMC_SLOT_TABLE_VR (in no model description); the answer is the
 *      address of its slot table (fmu_src/slave_base.py). A call that names anything else (a parameter, a
 *      local) goes to pythonfmu whole, which reads the same storage. HOSMC_DIRECT_SLOTS=0 in the
 *      environment turns this off (every call through pythonfmu, for comparison). Built in only when
 *      HOSMC_SLOT_TABLE is 1: a plain pythonfmu slave would raise on that value reference;
 *   6. direct step: with the slot table comes the slave's step function, which fmi2DoStep calls itself
 *      (holding the GIL, as pythonfmu does). Its result says whether the step was refused or raised and
 *      whether messages wait in the slave's log queue; if they do, an empty fmi2GetReal through pythonfmu
 *      delivers them (to the logger, and to the status of this call).
 * It compiles against the Python headers of the interpreter that builds the FMU and links nothing but libdl.
 */
#define _GNU_SOURCE
#include <Python.h>
#include <dlfcn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#if !defined(HOSMC_INNER) || !defined(HOSMC_LIBPYTHON) || !defined(HOSMC_PYHOME) || !defined(HOSMC_SITE)
#error "define HOSMC_INNER, HOSMC_LIBPYTHON, HOSMC_PYHOME and HOSMC_SITE"
#endif

#ifndef HOSMC_SLOT_TABLE
#define HOSMC_SLOT_TABLE 0 /* 1: the slave serves a slot table (a plain pythonfmu slave would raise) */
#endif

#ifndef HOSMC_FINALIZE_DELTA
#define HOSMC_FINALIZE_DELTA 0 /* unknown layout: nothing to release early */
#endif

#define FMI2_FUNCTIONS(X)                                                                                   \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance) X(SetupExperiment) \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset) X(GetReal) X(GetInteger)    \
    X(GetBoolean) X(GetString) X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate)          \
    X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)   \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep)          \
    X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)

#define DECLARE(name) static fmi2##name##TYPE *inner_##name;
FMI2_FUNCTIONS(DECLARE)

static void *inner_library = NULL;
static int live_instances = 0;

#define HOSMC_SLOT_TABLE_VR 0x7FFFFF00u
#define HOSMC_SLOT_TABLE_MAGIC 0x484F534D
#define HOSMC_SLOT_TABLE_VERSION 2
#define HOSMC_STEP_LOGGED 1
#define HOSMC_STEP_REFUSED 2
#define HOSMC_STEP_RAISED 4
#define HOSMC_MAX_SLOT_VR (1u << 20)
enum { SLOT_NONE = 0, SLOT_REAL, SLOT_BOOLEAN };

typedef struct {
    void *address;          /* a double (Real) or an int (Boolean) inside the slave's array */
    unsigned char kind;     /* SLOT_NONE: this value reference goes through pythonfmu */
    unsigned char writable; /* inputs */
} Slot;

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;  /* what the importer gave us */
    fmi2CallbackFunctions mine;  /* what pythonfmu gets: our logger, this struct as environment */
    fmi2String name;
    fmi2Status worst;            /* worst status logged during the current call */
    int logging_on;
    int quiet;                   /* the front's own probe: record the status, tell the host nothing */
    int dead;                    /* pythonfmu answered fmi2Fatal: do not call it again */
    int inner_alive;             /* the fatal status was the front's own: pythonfmu's instance still exists */
    Slot *slots;                 /* indexed by value reference; NULL: every call through pythonfmu */
    size_t slot_count;
    PyObject *slave, *step;      /* borrowed: the slave and its class's _direct_step; NULL: via pythonfmu */
    fmi2Real last_successful_time;
} Front;

/* The Python C API, resolved at load time from the process (a Python host, or the libpython we loaded) */
static struct {
    PyGILState_STATE (*ensure)(void);
    void (*release)(PyGILState_STATE);
    PyObject *(*from_double)(double);
    PyObject *(*call)(PyObject *, ...);
    long (*as_long)(PyObject *);
    void (*decref)(PyObject *);
    PyObject *(*occurred)(void);
    void (*clear)(void);
} py;

/* ---- loading ----------------------------------------------------------------------------------- */

static void own_directory(char *out, size_t size) {
    Dl_info info;
    out[0] = '\0';
    if (dladdr((void *)&own_directory, &info) && info.dli_fname) {
        snprintf(out, size, "%s", info.dli_fname);
        char *slash = strrchr(out, '/');
        if (slash) slash[1] = '\0'; else out[0] = '\0';
    }
}

static int start_python(char *error, size_t size) {
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!is_initialized) { /* not a Python host: bring libpython in, its symbols global for the extensions */
        if (!dlopen(HOSMC_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL)) {
            snprintf(error, size, "cannot load %s: %s", HOSMC_LIBPYTHON, dlerror());
            return 0;
        }
        is_initialized = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    }
    if (!is_initialized) { snprintf(error, size, "Py_IsInitialized not found"); return 0; }
    if (is_initialized()) return 1;

    void (*init_config)(PyConfig *) = (void (*)(PyConfig *))dlsym(RTLD_DEFAULT, "PyConfig_InitPythonConfig");
    PyStatus (*set_string)(PyConfig *, wchar_t **, const char *) =
        (PyStatus (*)(PyConfig *, wchar_t **, const char *))dlsym(RTLD_DEFAULT, "PyConfig_SetBytesString");
    PyStatus (*initialize)(const PyConfig *) = (PyStatus (*)(const PyConfig *))dlsym(RTLD_DEFAULT, "Py_InitializeFromConfig");
    void (*clear)(PyConfig *) = (void (*)(PyConfig *))dlsym(RTLD_DEFAULT, "PyConfig_Clear");
    int (*is_exception)(PyStatus) = (int (*)(PyStatus))dlsym(RTLD_DEFAULT, "PyStatus_Exception");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    PyThreadState *(*save_thread)(void) = (PyThreadState * (*)(void)) dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!init_config || !set_string || !initialize || !clear || !is_exception || !run || !save_thread) {
        snprintf(error, size, "libpython lacks the embedding API");
        return 0;
    }
    PyConfig config;
    init_config(&config);
    config.install_signal_handlers = 0; /* the host owns its signals */
    PyStatus status = set_string(&config, &config.home, HOSMC_PYHOME);
    if (!is_exception(status)) status = initialize(&config);
    clear(&config);
    if (is_exception(status)) {
        snprintf(error, size, "cannot start Python from %s: %s", HOSMC_PYHOME, status.err_msg ? status.err_msg : "?");
        return 0;
    }
    run("import sys\nfor _p in reversed('" HOSMC_SITE "'.split(':')):\n"
        "    if _p and _p not in sys.path: sys.path.insert(1, _p)\n");
    save_thread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure, as in a Python host */
    return 1;
}

static int load_inner(char *error, size_t size) {
    if (inner_library) return 1;
    if (!start_python(error, size)) return 0;
    char path[4096];
    own_directory(path, sizeof path);
    strncat(path, HOSMC_INNER, sizeof path - strlen(path) - 1);
    inner_library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!inner_library) { snprintf(error, size, "cannot load %s: %s", path, dlerror()); return 0; }
    const char *missing = NULL;
#define RESOLVE_PY(field, symbol) \
    py.field = dlsym(RTLD_DEFAULT, symbol); \
    if (!py.field && !missing) missing = symbol;
    RESOLVE_PY(ensure, "PyGILState_Ensure") RESOLVE_PY(release, "PyGILState_Release")
    RESOLVE_PY(from_double, "PyFloat_FromDouble") RESOLVE_PY(call, "PyObject_CallFunctionObjArgs")
    RESOLVE_PY(as_long, "PyLong_AsLong") RESOLVE_PY(decref, "Py_DecRef") RESOLVE_PY(occurred, "PyErr_Occurred")
    RESOLVE_PY(clear, "PyErr_Clear")
    if (missing) {
        snprintf(error, size, "libpython lacks %s", missing);
        return 0;
    }
#define RESOLVE(name)                                                                   \
    inner_##name = (fmi2##name##TYPE *)dlsym(inner_library, "fmi2" #name);              \
    if (!inner_##name && !missing) missing = "fmi2" #name;
    FMI2_FUNCTIONS(RESOLVE)
    if (missing) {
        snprintf(error, size, "%s lacks %s", path, missing);
        dlclose(inner_library);
        inner_library = NULL;
        return 0;
    }
    return 1;
}

/* ---- logging and status ------------------------------------------------------------------------- */

static void front_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                         fmi2String category, fmi2String message, ...) {
    Front *f = (Front *)env;
    if (status > f->worst) f->worst = status;
    if (f->quiet || !f->host.logger || (!f->logging_on && status < fmi2Warning)) return;
    char text[8192], escaped[16384];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    size_t j = 0;
    for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    f->host.logger(f->host.componentEnvironment, instance, status, category, escaped);
}

static fmi2Status settle(Front *f, fmi2Status status) {
    if (status == fmi2Fatal) f->dead = 1;
    if (f->worst >= fmi2Error && status < fmi2Error) return fmi2Error;
    return status;
}

#define FORWARD(name, ...)                                       \
    do {                                                         \
        Front *f_ = (Front *)c;                                  \
        if (!f_ || f_->dead) return fmi2Fatal;                   \
        f_->worst = fmi2OK;                                      \
        return settle(f_, inner_##name(f_->inner, __VA_ARGS__)); \
    } while (0)
#define FORWARD0(name)                                           \
    do {                                                         \
        Front *f_ = (Front *)c;                                  \
        if (!f_ || f_->dead) return fmi2Fatal;                   \
        f_->worst = fmi2OK;                                      \
        return settle(f_, inner_##name(f_->inner));              \
    } while (0)

/* ---- direct slots ----------------------------------------------------------------------------- */

static void unbind_slots(Front *f) {
    free(f->slots);
    f->slots = NULL;
    f->slot_count = 0;
    f->slave = f->step = NULL;
}

/* Read the slave's slot table; on anything unexpected, keep every call on pythonfmu's path. */
static void bind_slots(Front *f) {
    unbind_slots(f);
    const char *setting = getenv("HOSMC_DIRECT_SLOTS");
    if (!HOSMC_SLOT_TABLE || (setting && strcmp(setting, "0") == 0)) return;
    fmi2ValueReference vr = HOSMC_SLOT_TABLE_VR;
    fmi2Real address = 0.0;
    f->quiet = 1;
    f->worst = fmi2OK;
    fmi2Status status = inner_GetReal(f->inner, &vr, 1, &address);
    f->quiet = 0;
    if (status != fmi2OK || f->worst != fmi2OK || !(address > 0.0) || address >= 9007199254740992.0) return;
    const double *table = (const double *)(uintptr_t)address;
    if (table[0] != HOSMC_SLOT_TABLE_MAGIC || table[1] != HOSMC_SLOT_TABLE_VERSION) return;
    double count = table[2], slave = table[3], step = table[4];
    if (!(count >= 0.0 && count <= HOSMC_MAX_SLOT_VR) || !(slave > 0.0) || !(step > 0.0)) return;
    size_t n = (size_t)count, top = 0;
    for (size_t i = 0; i < n; i++) {
        const double *row = table + 5 + 4 * i;
        if (!(row[0] >= 0.0 && row[0] < HOSMC_MAX_SLOT_VR && row[3] > 0.0)) return;
        if ((size_t)row[0] + 1 > top) top = (size_t)row[0] + 1;
    }
    Slot *slots = (Slot *)calloc(top ? top : 1, sizeof(Slot));
    if (!slots) return;
    for (size_t i = 0; i < n; i++) {
        const double *row = table + 5 + 4 * i;
        Slot *slot = &slots[(size_t)row[0]];
        slot->kind = row[1] == 0.0 ? SLOT_REAL : row[1] == 1.0 ? SLOT_BOOLEAN : SLOT_NONE;
        slot->writable = row[2] != 0.0;
        slot->address = (void *)(uintptr_t)row[3];
    }
    f->slots = slots;
    f->slot_count = top;
    f->slave = (PyObject *)(uintptr_t)slave;
    f->step = (PyObject *)(uintptr_t)step;
}

/* fmi2DoStep through the slave's step method (item 6 above). */
static fmi2Status direct_step(Front *f, fmi2Real t, fmi2Real h) {
    PyGILState_STATE gil = py.ensure();
    PyObject *t_obj = py.from_double(t), *h_obj = py.from_double(h), *result = NULL;
    if (t_obj && h_obj) result = py.call(f->step, f->slave, t_obj, h_obj, NULL);
    long code = result ? py.as_long(result) : HOSMC_STEP_RAISED;
    if (py.occurred()) { /* the method lets no Exception out; anything else (a SystemExit, say) ends here */
        py.clear();
        code = HOSMC_STEP_RAISED;
    }
    if (result) py.decref(result);
    if (t_obj) py.decref(t_obj);
    if (h_obj) py.decref(h_obj);
    py.release(gil);
    f->worst = fmi2OK;
    if (code & HOSMC_STEP_LOGGED) { /* pythonfmu delivers the queued messages at the end of any call */
        fmi2ValueReference none = 0;
        fmi2Real ignored = 0.0;
        inner_GetReal(f->inner, &none, 0, &ignored);
    }
    if (code & HOSMC_STEP_RAISED) {
        if (!(code & HOSMC_STEP_LOGGED) && f->host.logger)
            f->host.logger(f->host.componentEnvironment, f->name, fmi2Fatal, "logStatusFatal",
                           "doStep failed in Python and left no message");
        f->dead = f->inner_alive = 1;
        return fmi2Fatal;
    }
    if (code & HOSMC_STEP_REFUSED) return settle(f, fmi2Discard);
    f->last_successful_time = t + h;
    return settle(f, fmi2OK);
}

/* True when every value reference of the call is a slot of this kind (and writable, for a set). */
static int direct(const Front *f, const fmi2ValueReference vr[], size_t n, const void *values, int kind,
                  int write) {
    if (!f || f->dead || !f->slots || n == 0 || !vr || !values) return 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= f->slot_count) return 0;
        const Slot *slot = &f->slots[vr[i]];
        if (slot->kind != kind || (write && !slot->writable)) return 0;
    }
    return 1;
}

/* ---- the FMI 2.0 API ---------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* pythonfmu's finalizePythonInterpreter (item 3): afterwards its static holds nothing to release twice. */
static void release_pythonfmu_state(void) {
#if HOSMC_FINALIZE_DELTA != 0
    void (*release_state)(void) = (void (*)(void))((char *)inner_Instantiate + (HOSMC_FINALIZE_DELTA));
    release_state();
#endif
}

static void release_at_exit(void) { /* the host exits with instances alive */
    if (live_instances > 0 && inner_library) release_pythonfmu_state();
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean logging_on) {
    char error[4096];
    if (!load_inner(error, sizeof error)) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Fatal, "logStatusFatal", "%s", error);
        else
            fprintf(stderr, "%s: %s\n", name ? name : "FMU", error);
        return NULL;
    }
    Front *f = (Front *)calloc(1, sizeof(Front));
    if (!f) return NULL;
    if (functions) f->host = *functions;
    f->mine = f->host;
    f->mine.logger = front_logger;
    f->mine.componentEnvironment = f;
    f->logging_on = logging_on;
    f->name = name;
    f->inner = inner_Instantiate(name, type, guid, resources, &f->mine, visible, fmi2True);
    if (!f->inner) {
        free(f);
        if (live_instances == 0) { dlclose(inner_library); inner_library = NULL; }
        return NULL;
    }
    live_instances++;
    static int exit_handler_set = 0;
    if (!exit_handler_set) { /* after pythonfmu's first instance: its static destructor is registered by now */
        exit_handler_set = atexit(release_at_exit) == 0;
    }
    bind_slots(f);
    return f;
}

void fmi2FreeInstance(fmi2Component c) {
    Front *f = (Front *)c;
    if (!f) return;
    if (!f->dead || f->inner_alive) inner_FreeInstance(f->inner);
    unbind_slots(f);
    free(f);
    if (--live_instances == 0 && inner_library) { /* nothing of pythonfmu's state lives on to the exit */
        release_pythonfmu_state();
        dlclose(inner_library);
        inner_library = NULL;
    }
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    Front *f = (Front *)c;
    if (f) f->logging_on = on;
    FORWARD(SetDebugLogging, on, n, categories);
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    if (c) ((Front *)c)->last_successful_time = start;
    FORWARD(SetupExperiment, tol_defined, tol, start, stop_defined, stop);
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD0(EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD0(ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD0(Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { /* pythonfmu makes a new slave: its slots are elsewhere */
    Front *f = (Front *)c;
    if (!f || f->dead) return fmi2Fatal;
    unbind_slots(f);
    f->worst = fmi2OK;
    fmi2Status status = settle(f, inner_Reset(f->inner));
    if (status <= fmi2Warning) bind_slots(f);
    return status;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Front *f = (Front *)c;
    if (direct(f, vr, n, v, SLOT_REAL, 0)) {
        for (size_t i = 0; i < n; i++) v[i] = *(const double *)f->slots[vr[i]].address;
        return fmi2OK;
    }
    FORWARD(GetReal, vr, n, v);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    FORWARD(GetInteger, vr, n, v);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Front *f = (Front *)c;
    if (direct(f, vr, n, v, SLOT_BOOLEAN, 0)) {
        for (size_t i = 0; i < n; i++) v[i] = *(const int *)f->slots[vr[i]].address ? fmi2True : fmi2False;
        return fmi2OK;
    }
    FORWARD(GetBoolean, vr, n, v);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    FORWARD(GetString, vr, n, v);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Front *f = (Front *)c;
    if (direct(f, vr, n, v, SLOT_REAL, 1)) {
        for (size_t i = 0; i < n; i++) *(double *)f->slots[vr[i]].address = v[i];
        return fmi2OK;
    }
    FORWARD(SetReal, vr, n, v);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    FORWARD(SetInteger, vr, n, v);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    FORWARD(SetBoolean, vr, n, v);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    FORWARD(SetString, vr, n, v);
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { FORWARD(GetFMUstate, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { FORWARD(SetFMUstate, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { FORWARD(FreeFMUstate, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    FORWARD(SerializedFMUstateSize, s, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    FORWARD(SerializeFMUstate, s, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    FORWARD(DeSerializeFMUstate, bytes, size, s);
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    FORWARD(GetDirectionalDerivative, u, nu, z, nz, dv, dz);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    FORWARD(SetRealInputDerivatives, vr, n, order, v);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    FORWARD(GetRealOutputDerivatives, vr, n, order, v);
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Front *f = (Front *)c;
    if (f && !f->dead && f->step) return direct_step(f, t, h);
    FORWARD(DoStep, t, h, no_prior);
}
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD0(CancelStep); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { FORWARD(GetStatus, k, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    Front *f = (Front *)c; /* pythonfmu did not see the steps the front made itself */
    if (f && !f->dead && f->step && k == fmi2LastSuccessfulTime && v) {
        *v = f->last_successful_time;
        return fmi2OK;
    }
    FORWARD(GetRealStatus, k, v);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    FORWARD(GetIntegerStatus, k, v);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    FORWARD(GetBooleanStatus, k, v);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    FORWARD(GetStringStatus, k, v);
}
