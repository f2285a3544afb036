/* A minimal non-Python FMI 2.0 co-simulation host: loads an FMU binary with RTLD_LOCAL (as importers do),
 * steps it with constant inputs and prints the first output after each step.
 * usage: c_host BINARY RESOURCE_URI GUID STEPS VR_OUT VR_IN=VALUE... [--no-unload]              */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%d] %s: ", status, name);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 3; }
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != fmi2OK) { \
    fprintf(stderr, "%s returned %d\n", #call, s_); return 4; } } while (0)

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: c_host BINARY RESOURCE_URI GUID STEPS VR_OUT VR=VALUE...\n"); return 2; }
    int unload = 1;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(SetReal) LOAD(GetReal) LOAD(DoStep) LOAD(Terminate) LOAD(FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("c_host", fmi2CoSimulation, argv[3], argv[2], &callbacks, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 5; }
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(EnterInitializationMode(c));
    CHECK(ExitInitializationMode(c));
    fmi2ValueReference out = (fmi2ValueReference)atoi(argv[5]);
    for (int i = 6; i < argc; i++) {
        if (strcmp(argv[i], "--no-unload") == 0) { unload = 0; continue; }
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        fmi2Real value = atof(strchr(argv[i], '=') + 1);
        CHECK(SetReal(c, &vr, 1, &value));
    }
    int steps = atoi(argv[4]);
    for (int k = 0; k < steps; k++) {
        CHECK(DoStep(c, k * 0.001, 0.001, fmi2True));
        fmi2Real y;
        CHECK(GetReal(c, &out, 1, &y));
        printf("%.17g\n", y);
    }
    CHECK(Terminate(c));
    FreeInstance(c);
    if (unload) dlclose(lib);
    return 0;
}
