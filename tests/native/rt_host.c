/* Steps the controller with rt_probe counting (tests/test_native_fmu.py): initialization uncounted, then
 * STEPS doSteps with inputs set and outputs read, counted; prints "allocations N opens N locks N" and the
 * spread of the steps' durations (max / median), the constant-work check.
 *
 * usage: rt_host BINARY GUID STEPS VR_X1 VR_X2 VR_U [RESOURCE_URI]  (run with LD_PRELOAD=rt_probe.so)
 */
#define _GNU_SOURCE
#include <math.h>
#include <time.h>

#include "fmi2_loader.h"

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}


int main(int argc, char **argv) {
    if (argc < 7) return 2;
    void (*rt_probe_start)(void) = (void (*)(void))dlsym(RTLD_DEFAULT, "rt_probe_start");
    void (*rt_probe_stop)(long *, long *, long *) = (void (*)(long *, long *, long *))dlsym(RTLD_DEFAULT,
                                                                                          "rt_probe_stop");
    if (!rt_probe_start || !rt_probe_stop) {
        printf("run with LD_PRELOAD=rt_probe.so\n");
        return 2;
    }
    Fmi2Calls fmi;
    if (fmi2_load(argv[1], &fmi) != 0) return 2;
    fmi2CallbackFunctions callbacks = {fmi2_quiet_logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi.Instantiate("rt", fmi2CoSimulation, argv[2], argc > 7 ? argv[7] : "file:///nowhere", &callbacks, fmi2False,
                                      fmi2False);
    if (!c) return 1;
    int steps = atoi(argv[3]);
    fmi2ValueReference x[2] = {(fmi2ValueReference)atoi(argv[4]), (fmi2ValueReference)atoi(argv[5])};
    fmi2ValueReference u = (fmi2ValueReference)atoi(argv[6]);
    if (fmi2_initialize(&fmi, c)) return 1;
    double *took = calloc((size_t)steps, sizeof(double)), out = 0.0;
    struct timespec a, b;
    int failures = 0;
    rt_probe_start();
    for (int k = 0; k < steps; k++) {
        double t = k * 1e-3, values[2] = {0.1 * cos(3.0 * t), -0.3 * sin(3.0 * t)};
        clock_gettime(CLOCK_MONOTONIC, &a);
        failures += fmi.SetReal(c, x, 2, values) != fmi2OK;
        failures += fmi.DoStep(c, t, 1e-3, fmi2True) != fmi2OK;
        failures += fmi.GetReal(c, &u, 1, &out) != fmi2OK;
        clock_gettime(CLOCK_MONOTONIC, &b);
        took[k] = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
    }
    long allocations, opens, locks;
    rt_probe_stop(&allocations, &opens, &locks);
    qsort(took, (size_t)steps, sizeof(double), compare);
    printf("allocations %ld opens %ld locks %ld failures %d\n", allocations, opens, locks, failures);
    printf("median_us %.4g p99_us %.4g\n", 1e6 * took[steps / 2], 1e6 * took[(int)(0.99 * steps)]);
    return 0;
}
