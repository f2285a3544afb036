/*
 * hosmc.master._fmi_calls: the master's per-step FMI 2.0 and FMI 3.0 calls, without ctypes.
 *
 * A Binding holds one instance's fmi2SetReal, fmi2GetReal, fmi2GetBoolean and fmi2DoStep (or, with fmi=3,
 * fmi3SetFloat64, fmi3GetFloat64, fmi3GetBoolean and fmi3DoStep: addresses that fmpy resolved), its component,
 * and the value references the master exchanges with it at every step. Under FMI 3.0 a value reference may
 * be an array: each direction then has a values vector (`count` values) and the position in it of every value
 * the master exchanges; inputs the master does not drive keep the vector's values (its `template`).
 * send(values), step(t, h) and read() are each one C call from Python: no argument conversion by ctypes,
 * no libffi, no arrays to fill from Python (the gain is in docs/internals.md, "Where the speed comes from").
 * The install requires it (setup.py); benchmarks/ctypes_calls.py keeps the ctypes path for the ablation.
 *
 * Any status but fmi2OK calls on_error(function name, status), which raises; its exception propagates.
 * The GIL is kept during the value calls (with the hosmc FMI front they never enter Python) and during
 * doStep unless release_gil is set (a compiled FMU: other Python threads may run while it steps).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>
#include "structmember.h"

/* the FMI 2.0 types this module passes (fmi2TypesPlatform.h, fmi2FunctionTypes.h) */
typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef int fmi2Status; /* fmi2OK = 0 */
typedef fmi2Status SetRealFn(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status GetRealFn(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef fmi2Status GetBooleanFn(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
typedef fmi2Status DoStepFn(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
/* FMI 3.0 (fmi3FunctionTypes.h): nValues after each array, a C bool, and the step's four outputs */
typedef unsigned char fmi3Boolean;
typedef int SetFloat64Fn(void *, const fmi2ValueReference[], size_t, const double[], size_t);
typedef int GetFloat64Fn(void *, const fmi2ValueReference[], size_t, double[], size_t);
typedef int GetBoolean3Fn(void *, const fmi2ValueReference[], size_t, fmi3Boolean[], size_t);
typedef int DoStep3Fn(void *, double, double, fmi3Boolean, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *, double *);

typedef struct {
    PyObject_HEAD
    SetRealFn *set_real;
    GetRealFn *get_real;
    GetBooleanFn *get_boolean;
    DoStepFn *do_step;
    fmi2Component component;
    int fmi;                        /* 2 or 3 */
    Py_ssize_t n_in, n_real, n_bool;    /* value references */
    fmi2ValueReference *in_vrs, *real_vrs, *bool_vrs;
    Py_ssize_t c_in, c_real, c_bool;    /* values they move (FMI 2.0: as many) */
    Py_ssize_t m_in, m_real, m_bool;    /* values the master exchanges */
    Py_ssize_t *p_in, *p_real, *p_bool; /* their positions among the moved ones (FMI 2.0: NULL, the same) */
    fmi2Real *in_values, *real_values;
    fmi2Boolean *bool_values;
    fmi3Boolean *bool3_values;
    int release_gil;
    double time_s; /* t of the latest doStep, for the error messages */
    PyObject *on_error;
} Binding;

static void free_arrays(Binding *self) {
    PyMem_Free(self->in_vrs);
    PyMem_Free(self->real_vrs);
    PyMem_Free(self->bool_vrs);
    PyMem_Free(self->in_values);
    PyMem_Free(self->real_values);
    PyMem_Free(self->bool_values);
    PyMem_Free(self->bool3_values);
    PyMem_Free(self->p_in);
    PyMem_Free(self->p_real);
    PyMem_Free(self->p_bool);
    self->in_vrs = self->real_vrs = self->bool_vrs = NULL;
    self->in_values = self->real_values = NULL;
    self->bool_values = NULL;
    self->bool3_values = NULL;
    self->p_in = self->p_real = self->p_bool = NULL;
    self->n_in = self->n_real = self->n_bool = 0;
    self->c_in = self->c_real = self->c_bool = self->m_in = self->m_real = self->m_bool = 0;
}

static void Binding_dealloc(Binding *self) {
    free_arrays(self);
    Py_XDECREF(self->on_error);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A list of value references into a new C array (at least one element, so never NULL on success). */
static int value_references(PyObject *sequence, fmi2ValueReference **out, Py_ssize_t *count) {
    PyObject *fast = PySequence_Fast(sequence, "value references must be a sequence of integers");
    if (!fast) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    fmi2ValueReference *vrs = PyMem_Calloc((size_t)n + 1, sizeof(fmi2ValueReference));
    if (!vrs) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        unsigned long vr = PyLong_AsUnsignedLong(PySequence_Fast_GET_ITEM(fast, i));
        if (PyErr_Occurred()) {
            PyMem_Free(vrs);
            Py_DECREF(fast);
            return -1;
        }
        vrs[i] = (fmi2ValueReference)vr;
    }
    Py_DECREF(fast);
    *out = vrs;
    *count = n;
    return 0;
}

/* An FMI 3.0 plan (value references, values they move, position of each exchanged value), checked. */
static int plan(PyObject *spec, fmi2ValueReference **vrs, Py_ssize_t *n, Py_ssize_t *count, Py_ssize_t **positions,
                Py_ssize_t *m) {
    PyObject *vr_list, *position_list;
    if (!PyArg_ParseTuple(spec, "OnO", &vr_list, count, &position_list)) return -1;
    if (value_references(vr_list, vrs, n) < 0) return -1;
    PyObject *fast = PySequence_Fast(position_list, "positions must be a sequence of integers");
    if (!fast) return -1;
    *m = PySequence_Fast_GET_SIZE(fast);
    *positions = PyMem_Calloc((size_t)*m + 1, sizeof(Py_ssize_t));
    if (!*positions) {
        Py_DECREF(fast);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < *m; i++) {
        Py_ssize_t at = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(fast, i));
        if (at < 0 || at >= *count) {
            if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "position %zd outside the %zd values", at, *count);
            Py_DECREF(fast);
            return -1;
        }
        (*positions)[i] = at;
    }
    Py_DECREF(fast);
    return 0;
}

static int Binding_init(Binding *self, PyObject *args, PyObject *kwargs) {
    static char *names[] = {"functions", "component", "inputs", "real_outputs", "boolean_outputs", "release_gil",
                            "on_error", "fmi", "template", NULL};
    PyObject *functions, *inputs, *reals, *bools, *on_error, *template = NULL;
    unsigned long long component, addresses[4];
    int release_gil, fmi = 2;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OKOOOpO|iO", names, &functions, &component, &inputs, &reals,
                                     &bools, &release_gil, &on_error, &fmi, &template))
        return -1;
    if (fmi != 2 && fmi != 3) {
        PyErr_SetString(PyExc_ValueError, "fmi must be 2 or 3");
        return -1;
    }
    if (!PyArg_ParseTuple(functions, "KKKK", &addresses[0], &addresses[1], &addresses[2], &addresses[3])) return -1;
    if (!PyCallable_Check(on_error)) {
        PyErr_SetString(PyExc_TypeError, "on_error must be callable");
        return -1;
    }
    free_arrays(self); /* __init__ may be called again: start afresh */
    self->fmi = fmi;
    if (fmi == 2) {
        if (value_references(inputs, &self->in_vrs, &self->n_in) < 0 ||
            value_references(reals, &self->real_vrs, &self->n_real) < 0 ||
            value_references(bools, &self->bool_vrs, &self->n_bool) < 0)
            return -1;
        self->c_in = self->m_in = self->n_in;
        self->c_real = self->m_real = self->n_real;
        self->c_bool = self->m_bool = self->n_bool;
    } else if (plan(inputs, &self->in_vrs, &self->n_in, &self->c_in, &self->p_in, &self->m_in) < 0 ||
               plan(reals, &self->real_vrs, &self->n_real, &self->c_real, &self->p_real, &self->m_real) < 0 ||
               plan(bools, &self->bool_vrs, &self->n_bool, &self->c_bool, &self->p_bool, &self->m_bool) < 0) {
        return -1;
    }
    self->in_values = PyMem_Calloc((size_t)self->c_in + 1, sizeof(fmi2Real));
    self->real_values = PyMem_Calloc((size_t)self->c_real + 1, sizeof(fmi2Real));
    self->bool_values = PyMem_Calloc((size_t)self->c_bool + 1, sizeof(fmi2Boolean));
    self->bool3_values = PyMem_Calloc((size_t)self->c_bool + 1, sizeof(fmi3Boolean));
    if (!self->in_values || !self->real_values || !self->bool_values || !self->bool3_values) {
        PyErr_NoMemory();
        return -1;
    }
    if (template && template != Py_None) { /* FMI 3.0: the input vector's values before the first send */
        PyObject *fast = PySequence_Fast(template, "template must be a sequence of floats");
        if (!fast) return -1;
        if (PySequence_Fast_GET_SIZE(fast) != self->c_in) {
            PyErr_Format(PyExc_ValueError, "the template has %zd values, the inputs move %zd",
                         PySequence_Fast_GET_SIZE(fast), self->c_in);
            Py_DECREF(fast);
            return -1;
        }
        for (Py_ssize_t i = 0; i < self->c_in; i++) self->in_values[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        Py_DECREF(fast);
        if (PyErr_Occurred()) return -1;
    }
    self->set_real = (SetRealFn *)(uintptr_t)addresses[0];
    self->get_real = (GetRealFn *)(uintptr_t)addresses[1];
    self->get_boolean = (GetBooleanFn *)(uintptr_t)addresses[2];
    self->do_step = (DoStepFn *)(uintptr_t)addresses[3];
    if (!self->set_real || !self->get_real || !self->get_boolean || !self->do_step || !component) {
        PyErr_SetString(PyExc_ValueError, "a function address or the component is null");
        return -1;
    }
    self->component = (fmi2Component)(uintptr_t)component;
    self->release_gil = release_gil;
    Py_INCREF(on_error);
    Py_XSETREF(self->on_error, on_error);
    return 0;
}

/* Non-zero status: on_error(function, status) raises (NULL); should it not, the call still fails. */
static PyObject *failed(Binding *self, const char *function, fmi2Status status) {
    PyObject *result = PyObject_CallFunction(self->on_error, "si", function, (int)status);
    if (result) {
        Py_DECREF(result);
        PyErr_Format(PyExc_RuntimeError, "%s returned status %d", function, (int)status);
    }
    return NULL;
}

static PyObject *Binding_send(Binding *self, PyObject *values) {
    PyObject *fast = PySequence_Fast(values, "send takes a sequence of floats");
    if (!fast) return NULL;
    if (PySequence_Fast_GET_SIZE(fast) != self->m_in) {
        PyErr_Format(PyExc_ValueError, "%zd value references but %zd values", self->m_in,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return NULL;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < self->m_in; i++) {
        double v = PyFloat_AsDouble(items[i]);
        if (v == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return NULL;
        }
        self->in_values[self->p_in ? self->p_in[i] : i] = v;
    }
    Py_DECREF(fast);
    if (self->n_in == 0) Py_RETURN_NONE;
    if (self->fmi == 3) {
        int status = ((SetFloat64Fn *)self->set_real)(self->component, self->in_vrs, (size_t)self->n_in,
                                                       self->in_values, (size_t)self->c_in);
        if (status) return failed(self, "fmi3SetFloat64", status);
        Py_RETURN_NONE;
    }
    fmi2Status status = self->set_real(self->component, self->in_vrs, (size_t)self->n_in, self->in_values);
    if (status) return failed(self, "fmi2SetReal", status);
    Py_RETURN_NONE;
}

static PyObject *Binding_step(Binding *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step takes t and h");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h = PyFloat_AsDouble(args[1]);
    if (PyErr_Occurred()) return NULL;
    self->time_s = t;
    fmi2Status status;
    if (self->fmi == 3) {
        fmi3Boolean event = 0, terminate = 0, early = 0;
        double reached = t;
        DoStep3Fn *do_step = (DoStep3Fn *)self->do_step;
        if (self->release_gil) {
            Py_BEGIN_ALLOW_THREADS
            status = do_step(self->component, t, h, 1, &event, &terminate, &early, &reached);
            Py_END_ALLOW_THREADS
        } else {
            status = do_step(self->component, t, h, 1, &event, &terminate, &early, &reached);
        }
        if (status) return failed(self, "fmi3DoStep", status);
        /* the master instantiates with eventModeUsed and earlyReturnAllowed false: any flag ends the run */
        if (terminate) return failed(self, "fmi3DoStep (terminateSimulation = true: the FMU asks to stop)", 0);
        if (event) return failed(self, "fmi3DoStep (eventHandlingNeeded = true, but Event Mode was not asked for)", 0);
        if (early) return failed(self, "fmi3DoStep (earlyReturn = true, but early return was not allowed)", 0);
        Py_RETURN_NONE;
    }
    if (self->release_gil) {
        Py_BEGIN_ALLOW_THREADS
        status = self->do_step(self->component, t, h, 1);
        Py_END_ALLOW_THREADS
    } else {
        status = self->do_step(self->component, t, h, 1);
    }
    if (status) return failed(self, "fmi2DoStep", status);
    Py_RETURN_NONE;
}

/* Every Real output, then every Boolean one as 0.0 / 1.0, in one tuple (a tuple of floats is soon left
 * alone by Python's cyclic collector, however many a recorder keeps; a list would be scanned again and again). */
static PyObject *Binding_read(Binding *self, PyObject *unused) {
    int status;
    if (self->n_real) {
        status = self->fmi == 3 ? ((GetFloat64Fn *)self->get_real)(self->component, self->real_vrs, (size_t)self->n_real,
                                                                    self->real_values, (size_t)self->c_real)
                                : self->get_real(self->component, self->real_vrs, (size_t)self->n_real, self->real_values);
        if (status) return failed(self, self->fmi == 3 ? "fmi3GetFloat64" : "fmi2GetReal", status);
    }
    if (self->n_bool) {
        status = self->fmi == 3 ? ((GetBoolean3Fn *)self->get_boolean)(self->component, self->bool_vrs,
                                                                        (size_t)self->n_bool, self->bool3_values,
                                                                        (size_t)self->c_bool)
                                : self->get_boolean(self->component, self->bool_vrs, (size_t)self->n_bool,
                                                    self->bool_values);
        if (status) return failed(self, self->fmi == 3 ? "fmi3GetBoolean" : "fmi2GetBoolean", status);
    }
    PyObject *values = PyTuple_New(self->m_real + self->m_bool);
    if (!values) return NULL;
    for (Py_ssize_t i = 0; i < self->m_real + self->m_bool; i++) {
        double v;
        if (i < self->m_real) {
            v = self->real_values[self->p_real ? self->p_real[i] : i];
        } else {
            Py_ssize_t j = self->p_bool ? self->p_bool[i - self->m_real] : i - self->m_real;
            v = (self->fmi == 3 ? self->bool3_values[j] != 0 : self->bool_values[j] != 0) ? 1.0 : 0.0;
        }
        PyObject *value = PyFloat_FromDouble(v);
        if (!value) {
            Py_DECREF(values);
            return NULL;
        }
        PyTuple_SET_ITEM(values, i, value);
    }
    return values;
}

static PyMethodDef Binding_methods[] = {
    {"send", (PyCFunction)Binding_send, METH_O, "fmi2SetReal of the inputs, from a sequence of floats"},
    {"step", (PyCFunction)(void (*)(void))Binding_step, METH_FASTCALL, "fmi2DoStep(t, h)"},
    {"read", (PyCFunction)Binding_read, METH_NOARGS, "The outputs (a tuple): Reals, then Booleans as 0.0 / 1.0"},
    {NULL, NULL, 0, NULL}};

static PyMemberDef Binding_members[] = {
    {"time_s", T_DOUBLE, offsetof(Binding, time_s), 0, "t of the latest doStep"}, {NULL, 0, 0, 0, NULL}};

static PyTypeObject BindingType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "hosmc.master._fmi_calls.Binding",
    .tp_doc = "One FMU instance's per-step calls: send(values), step(t, h), read()",
    .tp_basicsize = sizeof(Binding),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Binding_init,
    .tp_dealloc = (destructor)Binding_dealloc,
    .tp_methods = Binding_methods,
    .tp_members = Binding_members,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fmi_calls",
                                    "The master's per-step FMI 2.0 and 3.0 calls, without ctypes.", -1, NULL};

PyMODINIT_FUNC PyInit__fmi_calls(void) {
    if (PyType_Ready(&BindingType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&BindingType);
    if (PyModule_AddObject(m, "Binding", (PyObject *)&BindingType) < 0) {
        Py_DECREF(&BindingType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
