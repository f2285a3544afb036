/* The controller's doStep timed in a C host (benchmarks/bench_native.py): the first fmi2Instantiate, then
 * STEPS steps of one trajectory, each timed with CLOCK_MONOTONIC; prints "instantiate_s X" and one line
 * per step's duration in seconds (the script takes percentiles).
 *
 * usage: timing_host BINARY GUID RESOURCE_URI STEPS VR_X1 VR_X2 VR_U
 */
#include <math.h>
#include <time.h>

#include "fmi2_loader.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}


int main(int argc, char **argv) {
    if (argc < 8) return 2;
    Fmi2Calls fmi;
    if (fmi2_load(argv[1], &fmi) != 0) return 2;
    fmi2CallbackFunctions callbacks = {fmi2_quiet_logger, calloc, free, NULL, NULL};
    double start = now();
    fmi2Component c = fmi.Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &callbacks, fmi2False, fmi2False);
    printf("instantiate_s %.9g\n", now() - start);
    if (!c) return 1;
    int steps = atoi(argv[4]);
    fmi2ValueReference x[2] = {(fmi2ValueReference)atoi(argv[5]), (fmi2ValueReference)atoi(argv[6])};
    fmi2ValueReference u = (fmi2ValueReference)atoi(argv[7]);
    if (fmi2_initialize(&fmi, c)) return 1;
    double *took = malloc(sizeof(double) * (size_t)steps), sink = 0.0;
    for (int k = 0; k < steps; k++) {
        double t = k * 1e-3, values[2] = {0.1 * cos(3.0 * t), -0.3 * sin(3.0 * t)}, out;
        fmi.SetReal(c, x, 2, values);
        double before = now();
        if (fmi.DoStep(c, t, 1e-3, fmi2True) != fmi2OK) return 1;
        took[k] = now() - before;
        fmi.GetReal(c, &u, 1, &out);
        sink += out;
    }
    for (int k = 0; k < steps; k++) printf("%.9g\n", took[k]);
    fprintf(stderr, "checksum %.17g\n", sink);
    fmi.FreeInstance(c);
    return 0;
}
