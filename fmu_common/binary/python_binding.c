/*
 * The direct binding (hosmc_binding.h): a slave that serves it keeps its inputs and outputs in buffers that this
 * binary holds through the buffer protocol and reads and writes itself, and offers a step(t, h) that the binary
 * calls without the adapter. Anything unexpected leaves every call on the adapter's path, which reads the same
 * storage. Every function here runs with the GIL.
 */
#include <stdlib.h>
#include <string.h>

#include "python_api.h"


void hosmc_unbind(Instance *inst) {
    for (size_t i = 0; i < inst->backend->view_count; i++) py.release_buffer(&inst->backend->views[i]);
    free(inst->backend->views);
    free(inst->backend->slots);
    if (inst->backend->step) py.decref(inst->backend->step);
    inst->backend->views = NULL;
    inst->backend->slots = NULL;
    inst->backend->step = NULL;
    inst->backend->view_count = inst->backend->slot_count = 0;
}

/* Take the slave's buffers and layout (hosmc_binding.h); anything unexpected leaves every call on the
 * adapter's path, which reads the same storage. Called with the GIL. */
void hosmc_bind(Instance *inst) {
#ifdef HOSMC_NO_BINDING /* the ablation build: every call through the adapter */
    (void)inst;
    return;
#endif
    PyObject *binding = NULL;
    if (hosmc_invoke(inst, "binding", NULL, &binding) > ST_WARNING || !binding || binding == py.none) goto done;
    if (py.tuple_size(binding) != 4 || py.long_as_long(py.tuple_get(binding, 0)) != HOSMC_BINDING_VERSION) {
        hosmc_say(inst, ST_WARNING, "%s: the slave's binding is not version %d: every call goes through Python",
            inst->name, HOSMC_BINDING_VERSION);
        goto done;
    }
    PyObject *buffers = py.tuple_get(binding, 1), *layout = py.tuple_get(binding, 2);
    Py_ssize_t nbuf = py.tuple_size(buffers), nslot = py.tuple_size(layout);
    if (nbuf < 0 || nslot < 0) goto done;
    inst->backend->views = (Py_buffer *)calloc((size_t)nbuf + 1, sizeof(Py_buffer));
    for (Py_ssize_t i = 0; i < nbuf; i++) {
        if (py.get_buffer(py.tuple_get(buffers, i), &inst->backend->views[i], PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS)) {
            py.clear();
            goto fail;
        }
        inst->backend->view_count++;
    }
    size_t top = 0;
    for (Py_ssize_t i = 0; i < nslot; i++) {
        long vr = py.long_as_long(py.tuple_get(py.tuple_get(layout, i), 0));
        if (vr < 0 || vr > (1L << 24)) goto fail;
        if ((size_t)vr + 1 > top) top = (size_t)vr + 1;
    }
    inst->backend->slots = (Slot *)calloc(top ? top : 1, sizeof(Slot));
    inst->backend->slot_count = top;
    for (Py_ssize_t i = 0; i < nslot; i++) {
        PyObject *row = py.tuple_get(layout, i);
        long vr = py.long_as_long(py.tuple_get(row, 0)), kind = py.long_as_long(py.tuple_get(row, 1));
        long writable = py.long_as_long(py.tuple_get(row, 2)), b = py.long_as_long(py.tuple_get(row, 3));
        long index = py.long_as_long(py.tuple_get(row, 4));
        if (b < 0 || b >= nbuf || index < 0) goto fail;
        Py_buffer *view = &inst->backend->views[b];
        const char *format = view->format ? view->format : "B";
        int real = kind == HOSMC_KIND_REAL && !strcmp(format, "d") && view->itemsize == sizeof(double);
        int flag = kind == HOSMC_KIND_BOOLEAN && !strcmp(format, "i") && view->itemsize == sizeof(int);
        if ((!real && !flag) || (index + 1) * view->itemsize > view->len) goto fail;
        inst->backend->slots[vr].address = (char *)view->buf + index * view->itemsize;
        inst->backend->slots[vr].kind = (unsigned char)(kind + 1);
        inst->backend->slots[vr].writable = writable != 0;
    }
    inst->backend->step = py.tuple_get(binding, 3);
    py.incref(inst->backend->step);
    goto done;
fail:
    if (py.occurred()) py.clear();
    hosmc_say(inst, ST_WARNING, "%s: the slave's binding is malformed: every call goes through Python", inst->name);
    hosmc_unbind(inst);
done:
    if (binding) py.decref(binding);
}

int hosmc_bound(const Instance *inst, const unsigned vr[], size_t n, int kind, int write) {
    if (!inst->backend->slots || !vr) return 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= inst->backend->slot_count) return 0;
        const Slot *slot = &inst->backend->slots[vr[i]];
        if (slot->kind != kind + 1 || (write && !slot->writable)) return 0;
    }
    return 1;
}

/* The slave's own step(t, h), called without the adapter (the messages drained only when it logged). */
int hosmc_direct_step(Instance *inst, double t, double h) {
    PyObject *args[2] = {py.float_from(t), py.float_from(h)}; /* no tuple: the hot path */
    PyObject *result = args[0] && args[1] ? py.vectorcall(inst->backend->step, args, 2, NULL) : NULL;
    long code = result ? py.long_as_long(result) : HOSMC_STEP_RAISED;
    if (result) py.decref(result);
    for (int i = 0; i < 2; i++) if (args[i]) py.decref(args[i]);
    if (py.occurred()) { /* the step lets no Exception out; a BaseException (SystemExit, say) ends here */
        char text[HOSMC_MESSAGE_SIZE];
        hosmc_exception_text(text, sizeof text);
        hosmc_say(inst, ST_ERROR, "%s: %sDoStep at t = %.17g s: %s", inst->name, inst->front->prefix, t, text);
        code = HOSMC_STEP_RAISED;
    }
    int status = ST_OK;
    if (code & HOSMC_STEP_LOGGED) status = hosmc_invoke(inst, "drain", NULL, NULL);
    if (code & HOSMC_STEP_RAISED) status = ST_ERROR;
    else if ((code & HOSMC_STEP_REFUSED) && status < ST_DISCARD) status = ST_DISCARD;
    return (int)status;
}

