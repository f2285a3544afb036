/* A scripted, non-Python FMI 2.0 co-simulation host for the tests: it loads an FMU binary with RTLD_LOCAL
 * (as importers do) and runs the calls named on its command line against one instance, printing each call's
 * status on stdout ("name status"); the FMU's log messages go to stderr as "[status] category: text".
 *
 * usage: fmi_host BINARY GUID RESOURCE_URI COMMAND...
 * commands:
 *   inst | inst-me | inst-guid=G       fmi2Instantiate (co-simulation; Model Exchange; another GUID)
 *   setup enter exit terminate reset free
 *   step=T,H                           fmi2DoStep(T, H)
 *   setr=VR,V seti=VR,V getr=VR geti=VR
 *   getstate setstate freestate        on one saved state
 *   serialize                          size, then the bytes, kept for deserialize
 *   serialize-size=N                   fmi2SerializeFMUstate into a buffer of N bytes
 *   deserialize                        the kept bytes into the saved state
 *   deserialize-text=TEXT              these bytes instead
 *   lastsuccessful                     fmi2GetRealStatus(fmi2LastSuccessfulTime)
 *   threads=N,VR_IN,VR_OUT             two instances, each instantiated, stepped N times and freed in a thread of
 *                                      its own at once; prints their outputs ("a k value", "b k value")
 *   serial=N,VR_IN,VR_OUT              the same two instances one after the other, in this thread
 *   exit-now                           exit(0) with the instance alive (no free, library loaded)
 *   other=BINARY,GUID,URI,VR_OUT       a second FMU's library in the same process: instantiate, initialize,
 *                                      step once and print "other STATUS VALUE" (VR_OUT after the step)
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_loader.h"

#define logger fmi2_print_logger

static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2DoStepTYPE *DoStep;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetRealStatusTYPE *GetRealStatus;
} fmi;

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static const char *guid, *uri;

typedef struct {
    const char *name;
    int steps;
    fmi2ValueReference in, out;
    double input;
    double *outputs;
} Job;

/* One instance's whole life: instantiate, initialize, step with a constant input, free. */
static void *run_job(void *arg) {
    Job *job = (Job *)arg;
    fmi2Component c = fmi.Instantiate(job->name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (!c) return NULL;
    fmi.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    fmi.EnterInitializationMode(c);
    fmi.ExitInitializationMode(c);
    for (int k = 0; k < job->steps; k++) {
        double x = job->input * (1.0 + 0.01 * k);
        fmi.SetReal(c, &job->in, 1, &x);
        fmi.DoStep(c, k * 0.001, 0.001, fmi2True);
        fmi.GetReal(c, &job->out, 1, &job->outputs[k]);
    }
    fmi.Terminate(c);
    fmi.FreeInstance(c);
    return NULL;
}

static void two_instances(const char *spec, int threaded) {
    int steps = 0;
    unsigned in = 0, out = 0;
    sscanf(spec, "%d,%u,%u", &steps, &in, &out);
    Job jobs[2] = {{"a", steps, in, out, 0.1, calloc(steps, sizeof(double))},
                   {"b", steps, in, out, -0.2, calloc(steps, sizeof(double))}};
    if (threaded) {
        pthread_t threads[2];
        for (int i = 0; i < 2; i++) pthread_create(&threads[i], NULL, run_job, &jobs[i]);
        for (int i = 0; i < 2; i++) pthread_join(threads[i], NULL);
    } else {
        for (int i = 0; i < 2; i++) run_job(&jobs[i]);
    }
    for (int i = 0; i < 2; i++)
        for (int k = 0; k < steps; k++) printf("%s %d %.17g\n", jobs[i].name, k, jobs[i].outputs[k]);
}

#define LOAD(name) fmi.name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!fmi.name) { fprintf(stderr, "missing fmi2" #name "\n"); return 3; }

int main(int argc, char **argv) {
    if (argc < 4) { fprintf(stderr, "usage: fmi_host BINARY GUID RESOURCE_URI COMMAND...\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
    LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset) LOAD(DoStep) LOAD(SetReal) LOAD(GetReal)
    LOAD(SetInteger) LOAD(GetInteger) LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate)
    LOAD(SerializedFMUstateSize) LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(GetRealStatus)
    guid = argv[2];
    uri = argv[3];
    fmi2Component c = NULL;
    fmi2FMUstate state = NULL;
    char *bytes = NULL;
    size_t size = 0;
    for (int i = 4; i < argc; i++) {
        const char *cmd = argv[i], *arg = strchr(cmd, '=');
        arg = arg ? arg + 1 : "";
        int status = -1;
        if (!strcmp(cmd, "inst") || !strcmp(cmd, "inst-me") || !strncmp(cmd, "inst-guid=", 10)) {
            c = fmi.Instantiate("host", strcmp(cmd, "inst-me") ? fmi2CoSimulation : fmi2ModelExchange,
                                strncmp(cmd, "inst-guid=", 10) ? guid : arg, uri, &callbacks, fmi2False, fmi2True);
            printf("%s %s\n", cmd, c ? "instance" : "NULL");
            continue;
        } else if (!strcmp(cmd, "setup")) status = fmi.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        else if (!strcmp(cmd, "enter")) status = fmi.EnterInitializationMode(c);
        else if (!strcmp(cmd, "exit")) status = fmi.ExitInitializationMode(c);
        else if (!strcmp(cmd, "terminate")) status = fmi.Terminate(c);
        else if (!strcmp(cmd, "reset")) status = fmi.Reset(c);
        else if (!strcmp(cmd, "free")) { fmi.FreeInstance(c); status = 0; }
        else if (!strncmp(cmd, "step=", 5)) {
            double t = 0, h = 0;
            sscanf(arg, "%lf,%lf", &t, &h);
            status = fmi.DoStep(c, t, h, fmi2True);
        } else if (!strncmp(cmd, "setr=", 5) || !strncmp(cmd, "seti=", 5)) {
            unsigned vr = 0;
            double v = 0;
            sscanf(arg, "%u,%lf", &vr, &v);
            fmi2ValueReference r = vr;
            fmi2Integer n = (fmi2Integer)v;
            status = cmd[3] == 'r' ? fmi.SetReal(c, &r, 1, &v) : fmi.SetInteger(c, &r, 1, &n);
        } else if (!strncmp(cmd, "getr=", 5) || !strncmp(cmd, "geti=", 5)) {
            fmi2ValueReference r = (fmi2ValueReference)atoi(arg);
            double v = 0;
            fmi2Integer n = 0;
            status = cmd[3] == 'r' ? fmi.GetReal(c, &r, 1, &v) : fmi.GetInteger(c, &r, 1, &n);
            printf("%s %d %.17g\n", cmd, status, cmd[3] == 'r' ? v : (double)n);
            continue;
        } else if (!strcmp(cmd, "getstate")) status = fmi.GetFMUstate(c, &state);
        else if (!strcmp(cmd, "setstate")) status = fmi.SetFMUstate(c, state);
        else if (!strcmp(cmd, "freestate")) status = fmi.FreeFMUstate(c, &state);
        else if (!strcmp(cmd, "serialize") || !strncmp(cmd, "serialize-size=", 15)) {
            status = fmi.SerializedFMUstateSize(c, state, &size);
            if (status == 0) {
                size_t asked = cmd[9] == '-' ? (size_t)atol(arg) : size;
                free(bytes);
                bytes = calloc(asked + 64, 1);
                memset(bytes, 'Z', asked + 64); /* what lies past the state must stay untouched */
                status = fmi.SerializeFMUstate(c, state, (fmi2Byte *)bytes, asked);
                size_t untouched = 0;
                while (untouched < 64 && bytes[asked + untouched] == 'Z') untouched++;
                printf("serialized %zu bytes, %zu guard bytes untouched\n", size, untouched);
            }
        } else if (!strcmp(cmd, "deserialize")) status = fmi.DeSerializeFMUstate(c, (fmi2Byte *)bytes, size, &state);
        else if (!strncmp(cmd, "deserialize-text=", 17)) {
            status = fmi.DeSerializeFMUstate(c, (const fmi2Byte *)arg, strlen(arg), &state);
            printf("deserialize-text %d\n", status); /* not the text: it may hold spaces */
            continue;
        }
        else if (!strcmp(cmd, "lastsuccessful")) {
            double t = -1;
            status = fmi.GetRealStatus(c, fmi2LastSuccessfulTime, &t);
            printf("lastsuccessful %d %.17g\n", status, t);
            continue;
        } else if (!strncmp(cmd, "threads=", 8)) { two_instances(arg, 1); continue; }
        else if (!strncmp(cmd, "serial=", 7)) { two_instances(arg, 0); continue; }
        else if (!strcmp(cmd, "exit-now")) { fflush(stdout); exit(0); }
        else if (!strncmp(cmd, "other=", 6)) {
            char *spec = strdup(arg), *save = NULL;
            const char *binary = strtok_r(spec, ",", &save), *g = strtok_r(NULL, ",", &save);
            const char *u = strtok_r(NULL, ",", &save), *vr_text = strtok_r(NULL, ",", &save);
            void *other = binary ? dlopen(binary, RTLD_NOW | RTLD_LOCAL) : NULL;
            if (!other || !g || !u || !vr_text) { fprintf(stderr, "other: %s\n", dlerror()); return 3; }
            fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(other, "fmi2Instantiate");
            fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(other, "fmi2SetupExperiment");
            fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(other, "fmi2EnterInitializationMode");
            fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)dlsym(other, "fmi2ExitInitializationMode");
            fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(other, "fmi2DoStep");
            fmi2GetRealTYPE *get = (fmi2GetRealTYPE *)dlsym(other, "fmi2GetReal");
            fmi2FreeInstanceTYPE *release = (fmi2FreeInstanceTYPE *)dlsym(other, "fmi2FreeInstance");
            fmi2Component o = inst("other", fmi2CoSimulation, g, u, &callbacks, fmi2False, fmi2False);
            fmi2ValueReference vr = (fmi2ValueReference)atoi(vr_text);
            double value = 0;
            status = o ? setup(o, fmi2False, 0, 0, fmi2False, 0) | enter(o) | leave(o) | step(o, 0, 0.001, fmi2True)
                         | get(o, &vr, 1, &value) : -1;
            printf("other %d %.17g\n", status, value);
            if (o) release(o);
            dlclose(other);
            free(spec);
            continue;
        }
        else { fprintf(stderr, "unknown command %s\n", cmd); return 2; }
        printf("%s %d\n", cmd, status);
        fflush(stdout);
    }
    free(bytes);
    dlclose(lib);
    return 0;
}
