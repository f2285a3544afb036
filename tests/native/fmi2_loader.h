/* What the small C hosts of the tests and benchmarks share (step_host.c, rt_host.c, fmi_host.c,
 * benchmarks/native/timing_host.c): an FMI 2.0 binary loaded as importers load it (RTLD_LOCAL; LoadLibrary on
 * Windows), the calls they use, and a logger that prints "[status] name category: text" on stderr (or none). */
#ifndef FMI2_LOADER_H
#define FMI2_LOADER_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#include <windows.h>
#define FMI2_OPEN(path) (void *)LoadLibraryA(path)
#define FMI2_SYMBOL(lib, name) (void *)GetProcAddress((HMODULE)(lib), name)
#else
#include <dlfcn.h>
#define FMI2_OPEN(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define FMI2_SYMBOL(lib, name) dlsym(lib, name)
#endif

#if defined(__GNUC__)
#define FMI2_MAYBE_UNUSED __attribute__((unused)) /* each host takes what it needs of these */
#else
#define FMI2_MAYBE_UNUSED
#endif

typedef struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2DoStepTYPE *DoStep;
} Fmi2Calls;

/* the calls of the binary at `path`: 0, or -1 after a line on stdout naming what is missing */
FMI2_MAYBE_UNUSED static int fmi2_load(const char *path, Fmi2Calls *calls) {
    void *lib = FMI2_OPEN(path);
    if (!lib) {
        printf("cannot load %s\n", path);
        return -1;
    }
#define FMI2_GET(name)                                                                \
    if (!(calls->name = (fmi2##name##TYPE *)FMI2_SYMBOL(lib, "fmi2" #name))) {       \
        printf("missing fmi2%s\n", #name);                                            \
        return -1;                                                                    \
    }
    FMI2_GET(Instantiate) FMI2_GET(FreeInstance) FMI2_GET(SetupExperiment) FMI2_GET(EnterInitializationMode)
    FMI2_GET(ExitInitializationMode) FMI2_GET(SetReal) FMI2_GET(GetReal) FMI2_GET(DoStep)
#undef FMI2_GET
    return 0;
}

/* fmi2SetupExperiment(0), fmi2EnterInitializationMode, fmi2ExitInitializationMode: how many failed */
FMI2_MAYBE_UNUSED static int fmi2_initialize(const Fmi2Calls *fmi, fmi2Component c) {
    return (fmi->SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) +
           (fmi->EnterInitializationMode(c) != fmi2OK) + (fmi->ExitInitializationMode(c) != fmi2OK);
}

FMI2_MAYBE_UNUSED static void fmi2_print_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                              fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%d] %s %s: ", status, name ? name : "?", category ? category : "(null)");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

FMI2_MAYBE_UNUSED static void fmi2_quiet_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                              fmi2String category, fmi2String message, ...) {
    (void)env, (void)name, (void)status, (void)category, (void)message;
}

#endif
