/*
 * The Python back end (hosmc_backend.h): a pythonfmu slave, driven through pythonfmu's Python API by way of
 * fmu_common/adapter.py (the half that knows the variables). Every call takes the GIL and releases it before it
 * returns; Float64/Real and Boolean values of a bound slave are served from its buffers without Python
 * (python_binding.c).
 *
 * Build-time definitions: HOSMC_MODEL_IDENTIFIER, HOSMC_GUID, HOSMC_SLAVE_MODULE, HOSMC_SLAVE_CLASS; and
 * HOSMC_NO_BINDING for the benchmarks' ablation build (no direct binding).
 */
#define _GNU_SOURCE
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "hosmc_backend.h"
#include "python_api.h"

static PyObject *slave_class, *open_instance; /* from the slave module, once per process */

/* ---- calls into Python -------------------------------------------------------------------------- */

/* The current exception as text (and cleared). */
void hosmc_exception_text(char *out, size_t size) {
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
int hosmc_take_result(Instance *inst, PyObject *result, PyObject **payload, const char *function) {
    if (payload) *payload = NULL;
    if (!result || py.tuple_size(result) != 3) {
        char text[HOSMC_MESSAGE_SIZE] = "the adapter gave no result";
        if (py.occurred()) hosmc_exception_text(text, sizeof text);
        hosmc_say(inst, ST_ERROR, "%s: %s: %s", inst->name, function, text);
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

int hosmc_invoke(Instance *inst, const char *method, PyObject *args, PyObject **payload) {
    PyObject *bound = py.getattr(inst->backend->adapter, method), *result = NULL;
    if (bound) result = py.call(bound, args);
    if (bound) py.decref(bound);
    if (args) py.decref(args);
    return hosmc_take_result(inst, result, payload, method);
}

PyObject *hosmc_tuple_of(int count, ...) {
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

/* one adapter method with the GIL: its status */
static int call_adapter(Instance *inst, const char *method, PyObject *(*make_args)(void *), void *context) {
    PyGILState_STATE gil = py.ensure();
    int status = hosmc_invoke(inst, method, make_args ? make_args(context) : NULL, NULL);
    py.release(gil);
    return status;
}

/* ---- resources, the slave module, instances ---------------------------------------------------- */

int hosmc_backend_check_resources(const char *folder, const char *location, char *why, size_t size) {
    struct stat info;
    char module[4400];
    if (stat(folder, &info) != 0 || !S_ISDIR(info.st_mode)) {
        snprintf(why, size, "the resources folder %s (from %s) does not exist", folder, location);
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
        char text[HOSMC_MESSAGE_SIZE];
        hosmc_exception_text(text, sizeof text);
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

/* The FMI 3.0 front's values per value reference (arrays), from the adapter. */
static int take_extents(Instance *inst) {
    PyObject *extents = NULL;
    int status = hosmc_invoke(inst, "extents", NULL, &extents);
    if (status > ST_WARNING || !extents) {
        if (extents) py.decref(extents);
        return 0;
    }
    Py_ssize_t count = py.tuple_size(extents);
    Backend *be = inst->backend;
    be->extent = (unsigned *)calloc(count > 0 ? (size_t)count : 1, sizeof(unsigned));
    inst->extent = be->extent;
    inst->extent_count = count > 0 ? (size_t)count : 0;
    for (Py_ssize_t i = 0; i < count; i++) be->extent[i] = (unsigned)py.long_as_long(py.tuple_get(extents, i));
    py.decref(extents);
    if (py.occurred()) { py.clear(); return 0; }
    return 1;
}

int hosmc_backend_alive(Instance *inst, const char *function) {
    if (py.is_initialized() && !(py.is_finalizing && py.is_finalizing())) return 1;
    hosmc_say(inst, ST_FATAL, "%s: %s: the Python interpreter is gone (the host finalized it)", inst->name, function);
    return 0;
}

int hosmc_backend_open(Instance *inst, const char *folder, int visible, char *why, size_t size) {
    if (!hosmc_python_ensure(folder, why, size)) return -1;
    inst->backend = (Backend *)calloc(1, sizeof(Backend));
    if (!inst->backend) { snprintf(why, size, "out of memory"); return -1; }
    PyGILState_STATE gil = py.ensure();
    int imported = import_slave(folder, why, size); /* under the GIL alone: an import may release it */
    PyObject *adapter = NULL;
    int status = ST_ERROR;
    if (imported) {
        why[0] = '\0'; /* from here on the adapter's messages say why */
        PyObject *result = py.call(open_instance, hosmc_tuple_of(5, (py.incref(slave_class), slave_class),
                                                                 py.str_from(inst->name), py.str_from_fs(folder),
                                                                 py.bool_from(visible),
                                                                 py.long_from_long(inst->front->version)));
        status = hosmc_take_result(inst, result, &adapter, "instantiate");
    }
    if (status <= ST_WARNING && adapter && adapter != py.none) {
        inst->backend->adapter = adapter;
        if (inst->front->version == 3 && !take_extents(inst)) {
            snprintf(why, size, "the adapter gave no array extents");
            status = ST_ERROR;
        }
    }
    if (status > ST_WARNING || !adapter || adapter == py.none) {
        if (adapter) py.decref(adapter);
        py.release(gil);
        free(inst->backend->extent);
        free(inst->backend);
        inst->backend = NULL;
        return -1;
    }
    hosmc_bind(inst);
    py.release(gil);
    return 0;
}

void hosmc_backend_close(Instance *inst) {
    Backend *be = inst->backend;
    if (!be) return;
    if (py.is_initialized() && !(py.is_finalizing && py.is_finalizing())) {
        PyGILState_STATE gil = py.ensure();
        hosmc_unbind(inst);
        if (be->adapter) py.decref(be->adapter);
        py.release(gil);
    } /* else the interpreter is gone, and with it every object this instance held */
    free(be->extent);
    free(be);
    inst->backend = NULL;
    inst->extent = NULL;
}

/* ---- the state machine's events ----------------------------------------------------------------- */

typedef struct {
    int tol_defined, stop_defined;
    double tol, start, stop;
} Experiment;

static PyObject *experiment_args(void *context) {
    const Experiment *e = (const Experiment *)context;
    return hosmc_tuple_of(3, e->tol_defined ? py.float_from(e->tol) : none_ref(), py.float_from(e->start),
                          e->stop_defined ? py.float_from(e->stop) : none_ref());
}

int hosmc_backend_setup(Instance *inst, int tol_defined, double tol, double start, int stop_defined, double stop) {
    Experiment e = {tol_defined, stop_defined, tol, start, stop};
    return call_adapter(inst, "setup_experiment", experiment_args, &e);
}

int hosmc_backend_event(Instance *inst, int event) {
    static const char *const methods[] = {"enter_initialization_mode", "exit_initialization_mode", "terminate"};
    return call_adapter(inst, methods[event], NULL, NULL);
}

int hosmc_backend_reset(Instance *inst) {
    PyGILState_STATE gil = py.ensure();
    hosmc_unbind(inst);
    int status = hosmc_invoke(inst, "reset", NULL, NULL);
    if (status <= ST_WARNING) hosmc_bind(inst);
    py.release(gil);
    return status;
}

/* ---- values ------------------------------------------------------------------------------------- */

/* The slots a call may use: Real/Float64 values both ways, Boolean outputs read (kind numbers: the fronts'). */
static int bind_kind(int kind, int set) {
    if (kind == 0) return HOSMC_KIND_REAL;
    return kind == 2 && !set ? HOSMC_KIND_BOOLEAN : -1;
}

int hosmc_backend_get(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, void *values) {
    int slots = bind_kind(kind, 0);
    if (slots >= 0 && hosmc_bound(inst, vr, n, slots, 0)) {
        const Slot *table = inst->backend->slots;
        for (size_t i = 0; i < n; i++) {
            const void *address = table[vr[i]].address;
            if (slots == HOSMC_KIND_REAL) ((double *)values)[i] = *(const double *)address;
            else if (ctype == C_BOOL) ((unsigned char *)values)[i] = *(const int *)address != 0;
            else ((int *)values)[i] = *(const int *)address != 0;
        }
        return ST_OK;
    }
    PyGILState_STATE gil = py.ensure();
    PyObject *vrs = py.tuple_new((Py_ssize_t)n), *payload = NULL;
    for (size_t i = 0; i < n; i++) py.tuple_set(vrs, (Py_ssize_t)i, py.long_from_unsigned(vr[i]));
    int status = hosmc_invoke(inst, "get", hosmc_tuple_of(2, py.long_from_long(kind), vrs), &payload);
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
    py.release(gil);
    return status;
}

int hosmc_backend_set(Instance *inst, int kind, int ctype, const unsigned vr[], size_t n, const void *values) {
    if (bind_kind(kind, 1) == HOSMC_KIND_REAL && hosmc_bound(inst, vr, n, HOSMC_KIND_REAL, 1)) {
        const Slot *table = inst->backend->slots; /* inputs: checked by the slave's step */
        for (size_t i = 0; i < n; i++) *(double *)table[vr[i]].address = ((const double *)values)[i];
        return ST_OK;
    }
    PyGILState_STATE gil = py.ensure();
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
    int status = hosmc_invoke(inst, "set", hosmc_tuple_of(4, py.long_from_long(kind), vrs, items,
                                                          py.long_from_long(inst->state)), NULL);
    py.release(gil);
    return status;
}

/* ---- stepping ----------------------------------------------------------------------------------- */

typedef struct {
    double t, h;
} Step;

static PyObject *step_args(void *context) {
    const Step *s = (const Step *)context;
    return hosmc_tuple_of(2, py.float_from(s->t), py.float_from(s->h));
}

int hosmc_backend_step(Instance *inst, double t, double h) {
    if (!inst->backend->step) {
        Step s = {t, h};
        return call_adapter(inst, "do_step", step_args, &s);
    }
    PyGILState_STATE gil = py.ensure();
    int status = hosmc_direct_step(inst, t, h);
    py.release(gil);
    return status;
}

/* ---- FMU states: the adapter's state objects ---------------------------------------------------- */

int hosmc_backend_state_get(Instance *inst, void **object) {
    PyGILState_STATE gil = py.ensure();
    PyObject *made = NULL;
    int status = hosmc_invoke(inst, "get_state", NULL, &made);
    if (status > ST_WARNING && made) {
        py.decref(made);
        made = NULL;
    }
    py.release(gil);
    *object = made;
    return status;
}

int hosmc_backend_state_set(Instance *inst, void *object) {
    PyGILState_STATE gil = py.ensure();
    py.incref((PyObject *)object);
    int status = hosmc_invoke(inst, "set_state", hosmc_tuple_of(1, (PyObject *)object), NULL);
    py.release(gil);
    return status;
}

void hosmc_backend_state_free(Instance *inst, void *object) {
    (void)inst;
    if (!object || !py.is_initialized() || (py.is_finalizing && py.is_finalizing())) return;
    PyGILState_STATE gil = py.ensure();
    py.decref((PyObject *)object);
    py.release(gil);
}

int hosmc_backend_state_bytes(Instance *inst, void *object, unsigned char **data, size_t *size) {
    PyGILState_STATE gil = py.ensure();
    PyObject *bytes = NULL;
    py.incref((PyObject *)object);
    int status = hosmc_invoke(inst, "serialize", hosmc_tuple_of(1, (PyObject *)object), &bytes);
    char *raw;
    Py_ssize_t length;
    *data = NULL;
    if (status <= ST_WARNING && bytes && bytes != py.none && py.bytes_as(bytes, &raw, &length) == 0) {
        *data = (unsigned char *)malloc(length > 0 ? (size_t)length : 1);
        if (*data) {
            memcpy(*data, raw, (size_t)length);
            *size = (size_t)length;
        }
    } else if (status <= ST_WARNING) {
        status = ST_ERROR;
    }
    if (py.occurred()) py.clear();
    if (bytes) py.decref(bytes);
    py.release(gil);
    return *data ? status : ST_ERROR;
}

int hosmc_backend_state_load(Instance *inst, const unsigned char *data, size_t size, void **object) {
    PyGILState_STATE gil = py.ensure();
    PyObject *made = NULL;
    int status = hosmc_invoke(inst, "deserialize", hosmc_tuple_of(1, py.bytes_from((const char *)data,
                                                                                   (Py_ssize_t)size)), &made);
    if (status > ST_WARNING && made) {
        py.decref(made);
        made = NULL;
    }
    py.release(gil);
    *object = made;
    return made ? status : ST_ERROR;
}
