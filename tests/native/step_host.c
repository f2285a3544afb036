/* A minimal FMI 2.0 co-simulation host that builds for Linux and Windows alike (tests/test_native_targets.py
 * runs it natively, under wine and under qemu-user): it loads the controller's binary, sets the inputs to a
 * fixed trajectory, steps STEPS times and prints every output after each step with 17 digits, one line per
 * step; its last line is "ok" when every call returned fmi2OK.
 *
 * usage: step_host BINARY GUID STEPS VR_X1 VR_X2 VR_U [VR_OUT...]
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#include <windows.h>
#define LOAD(path) (void *)LoadLibraryA(path)
#define SYMBOL(lib, name) (void *)GetProcAddress((HMODULE)(lib), name)
#else
#include <dlfcn.h>
#define LOAD(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#endif

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%d] %s %s: ", status, name ? name : "?", category ? category : "?");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define GET(type, name) type name = (type)SYMBOL(lib, #name); if (!name) { printf("missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s BINARY GUID STEPS VR_X1 VR_X2 VR_OUT...\n", argv[0]);
        return 2;
    }
    void *lib = LOAD(argv[1]);
    if (!lib) {
        printf("cannot load %s\n", argv[1]);
        return 2;
    }
    GET(fmi2InstantiateTYPE *, fmi2Instantiate)
    GET(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
    GET(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
    GET(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
    GET(fmi2SetRealTYPE *, fmi2SetReal)
    GET(fmi2GetRealTYPE *, fmi2GetReal)
    GET(fmi2DoStepTYPE *, fmi2DoStep)
    GET(fmi2FreeInstanceTYPE *, fmi2FreeInstance)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, argv[2], "file:///nowhere", &callbacks, fmi2False,
                                      fmi2False);
    if (!c) {
        printf("instantiate failed\n");
        return 1;
    }
    int steps = atoi(argv[3]), failures = 0;
    fmi2ValueReference x[2] = {(fmi2ValueReference)atoi(argv[4]), (fmi2ValueReference)atoi(argv[5])};
    int outputs = argc - 6;
    fmi2ValueReference out[32];
    for (int i = 0; i < outputs && i < 32; i++) out[i] = (fmi2ValueReference)atoi(argv[6 + i]);
    failures += fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK;
    failures += fmi2EnterInitializationMode(c) != fmi2OK;
    failures += fmi2ExitInitializationMode(c) != fmi2OK;
    const double h = 1e-3;
    for (int k = 0; k < steps; k++) {
        double t = k * h, values[2] = {0.1 * cos(3.0 * t), -0.3 * sin(3.0 * t)}, got[32];
        failures += fmi2SetReal(c, x, 2, values) != fmi2OK;
        failures += fmi2DoStep(c, t, h, fmi2True) != fmi2OK;
        failures += fmi2GetReal(c, out, (size_t)outputs, got) != fmi2OK;
        for (int i = 0; i < outputs; i++) printf("%s%.17g", i ? " " : "", got[i]);
        printf("\n");
    }
    fmi2FreeInstance(c);
    printf(failures ? "failed %d\n" : "ok\n", failures);
    return failures != 0;
}
