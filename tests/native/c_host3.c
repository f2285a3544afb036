/* A minimal non-Python FMI 3.0 co-simulation host: loads an FMU binary with RTLD_LOCAL (as importers do),
 * sets one Float64 array input (all its elements), steps and prints the first output after each step, with
 * the step's flags checked. Used by tests/test_fmi3.py with an empty environment.
 * usage: c_host3 BINARY RESOURCE_PATH TOKEN STEPS VR_OUT VR_IN V1[,V2...] [--no-unload]                 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d] %s: %s\n", status, category, message);
}

#define LOAD(name) fmi3##name##TYPE *name = (fmi3##name##TYPE *)dlsym(lib, "fmi3" #name); \
    if (!name) { fprintf(stderr, "missing fmi3" #name "\n"); return 3; }
#define CHECK(call) do { fmi3Status s_ = (call); if (s_ != fmi3OK) { \
    fprintf(stderr, "%s returned %d\n", #call, s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc < 8) { fprintf(stderr, "usage: c_host3 BINARY RESOURCE_PATH TOKEN STEPS VR_OUT VR_IN VALUES\n"); return 2; }
    int unload = !(argc > 8 && strcmp(argv[8], "--no-unload") == 0);
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(InstantiateCoSimulation) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(SetFloat64) LOAD(GetFloat64) LOAD(DoStep) LOAD(Terminate) LOAD(FreeInstance)
    fmi3Instance c = InstantiateCoSimulation("c_host3", argv[3], argv[2], fmi3False, fmi3False, fmi3False,
                                             fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 5; }
    CHECK(EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CHECK(ExitInitializationMode(c));
    fmi3ValueReference out = (fmi3ValueReference)atoi(argv[5]), in = (fmi3ValueReference)atoi(argv[6]);
    fmi3Float64 values[16];
    size_t n = 0;
    for (char *item = strtok(argv[7], ","); item && n < 16; item = strtok(NULL, ",")) values[n++] = atof(item);
    CHECK(SetFloat64(c, &in, 1, values, n));
    int steps = atoi(argv[4]);
    for (int k = 0; k < steps; k++) {
        fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
        fmi3Float64 reached = -1.0;
        CHECK(DoStep(c, k * 0.001, 0.001, fmi3True, &event, &terminate, &early, &reached));
        if (event || terminate || early || reached != k * 0.001 + 0.001) {
            fprintf(stderr, "fmi3DoStep flags: event %d terminate %d early %d lastSuccessfulTime %.17g\n", event,
                    terminate, early, reached);
            return 6;
        }
        fmi3Float64 y;
        CHECK(GetFloat64(c, &out, 1, &y, 1));
        printf("%.17g\n", y);
    }
    CHECK(Terminate(c));
    FreeInstance(c);
    if (unload) dlclose(lib);
    return 0;
}
