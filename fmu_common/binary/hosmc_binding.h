/*
 * The one protocol between the hosmc FMU binary's Python back end (python_backend.c, python_binding.c) and
 * the Python side of an FMU (fmu_common/adapter.py and fmu_common/slave.py); tests/test_binary.py checks that
 * the Python constants equal these. The state bits are every front's (hosmc_front.h includes this header).
 *
 * Every adapter call returns a tuple (status, payload, messages):
 *   status   an fmi2Status (0..4), or HOSMC_REFUSED: the call was refused before it changed anything
 *            (fmi2Error to the host, the instance keeps its state in the FMI state machine);
 *   payload  the values asked for, a state object, bytes, or None;
 *   messages a tuple of (status, category, text) for the host's logger.
 *
 * A slave that serves the direct binding (fmu_common.slave.HosmcSlave) answers fmi_binding() with
 * (version, buffers, layout, step):
 *   buffers  a tuple of objects exporting a writable, C-contiguous buffer ("d" doubles, "i" ints);
 *            the binary holds each buffer (Py_buffer) for the life of the slave, which pins it;
 *   layout   a tuple of (value_reference, kind, writable, buffer_index, element_index);
 *   step     a callable step(t, h) -> int of HOSMC_STEP_* bits, which never raises.
 */
#ifndef HOSMC_BINDING_H
#define HOSMC_BINDING_H

#define HOSMC_BINDING_VERSION 3

#define HOSMC_REFUSED 6 /* fmi2Error, state machine unchanged */

#define HOSMC_KIND_REAL 0    /* an element of a "d" buffer: fmi2Real */
#define HOSMC_KIND_BOOLEAN 1 /* an element of an "i" buffer: fmi2Boolean (0 or 1) */

#define HOSMC_STEP_LOGGED 1  /* messages wait: the binary asks the adapter to drain them */
#define HOSMC_STEP_REFUSED 2 /* do_step returned False: fmi2Discard, or fmi2Error if an error was logged */
#define HOSMC_STEP_RAISED 4  /* do_step raised: fmi2Error, the traceback is among the messages */

#define HOSMC_MAX_STATE_BYTES (16u * 1024u * 1024u) /* a larger serialized state is refused unread */

/* The FMI 2.0 co-simulation states (bits, so that a call's allowed states are one mask) */
#define HOSMC_INSTANTIATED 1
#define HOSMC_INITIALIZATION_MODE 2
#define HOSMC_STEP_COMPLETE 4
#define HOSMC_STEP_FAILED 8
#define HOSMC_TERMINATED 16
#define HOSMC_ERROR 32
#define HOSMC_FATAL 64

#endif
