/*
 * The Python back end's own declarations (python_host.c, python_binding.c, python_backend.c): the Python C API
 * resolved at run time from the process (the binary links no libpython), and what a Python instance holds.
 */
#ifndef HOSMC_PYTHON_API_H
#define HOSMC_PYTHON_API_H

#include <Python.h>
#include <stddef.h>

#include "hosmc_front.h"

#if !defined(HOSMC_SLAVE_MODULE) || !defined(HOSMC_SLAVE_CLASS)
#error "define HOSMC_SLAVE_MODULE and HOSMC_SLAVE_CLASS (the pythonfmu slave the binary drives)"
#endif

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

/* Join the process's interpreter, or find one and start it (docs/internals.md, "Where Python comes from"); 1, or
 * 0 with the reason. `resources` holds hosmc_python.txt, the building interpreter. Thread-safe. */
int hosmc_python_ensure(const char *resources, char *error, size_t size);

typedef struct {
    void *address;
    unsigned char kind; /* 0: not bound (the call goes through the adapter); else HOSMC_KIND_* + 1 */
    unsigned char writable;
} Slot;

/* A Python instance: the adapter's Instance, and the slave's direct binding (hosmc_binding.h) */
struct Backend {
    PyObject *adapter;
    PyObject *step;   /* the slave's direct step, or NULL */
    Py_buffer *views; /* the slave's buffers, held */
    size_t view_count;
    Slot *slots;      /* indexed by value reference */
    size_t slot_count;
    unsigned *extent; /* FMI 3.0: values per value reference, from the adapter */
};

/* calls into the adapter (with the GIL): adapter.method(*args), args stolen (NULL: none); the messages delivered */
int hosmc_invoke(Instance *inst, const char *method, PyObject *args, PyObject **payload);
int hosmc_take_result(Instance *inst, PyObject *result, PyObject **payload, const char *function);
void hosmc_exception_text(char *out, size_t size);
PyObject *hosmc_tuple_of(int count, ...); /* steals every item */

/* the direct binding (with the GIL) */
void hosmc_bind(Instance *inst);
void hosmc_unbind(Instance *inst);
int hosmc_bound(const Instance *inst, const unsigned vr[], size_t n, int kind, int write);
int hosmc_direct_step(Instance *inst, double t, double h);

#endif
