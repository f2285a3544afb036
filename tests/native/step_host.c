/* A minimal FMI 2.0 co-simulation host that builds for Linux and Windows alike (tests/test_native_targets.py
 * runs it natively, under wine and under qemu-user): it loads the controller's binary, sets the inputs to a
 * fixed trajectory, steps STEPS times and prints every output after each step with 17 digits, one line per
 * step; its last line is "ok" when every call returned fmi2OK.
 *
 * usage: step_host BINARY GUID STEPS VR_X1 VR_X2 VR_U [VR_OUT...]
 */
#include <math.h>

#include "fmi2_loader.h"

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: %s BINARY GUID STEPS VR_X1 VR_X2 VR_OUT...\n", argv[0]);
        return 2;
    }
    Fmi2Calls fmi;
    if (fmi2_load(argv[1], &fmi) != 0) return 2;
    fmi2CallbackFunctions callbacks = {fmi2_print_logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi.Instantiate("host", fmi2CoSimulation, argv[2], "file:///nowhere", &callbacks, fmi2False,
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
    failures += fmi2_initialize(&fmi, c);
    const double h = 1e-3;
    for (int k = 0; k < steps; k++) {
        double t = k * h, values[2] = {0.1 * cos(3.0 * t), -0.3 * sin(3.0 * t)}, got[32];
        failures += fmi.SetReal(c, x, 2, values) != fmi2OK;
        failures += fmi.DoStep(c, t, h, fmi2True) != fmi2OK;
        failures += fmi.GetReal(c, out, (size_t)outputs, got) != fmi2OK;
        for (int i = 0; i < outputs; i++) printf("%s%.17g", i ? " " : "", got[i]);
        printf("\n");
    }
    fmi.FreeInstance(c);
    printf(failures ? "failed %d\n" : "ok\n", failures);
    return failures != 0;
}
