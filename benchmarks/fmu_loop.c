/* Steps an FMI 2.0 Co-Simulation binary in a plain C loop and prints the cost per
 * step in microseconds: the FMU's own compute, with no Python in the way.
 * Usage: fmu_loop LIBRARY.so GUID N_STEPS STEP_SIZE VR_U1 VR_U2 VR_OUT...
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env, (void)status, (void)category;
    fprintf(stderr, "[%s] %s\n", name, message);
}

#define LOAD(f) f##TYPE *f = (f##TYPE *)dlsym(lib, #f); if (!f) return fail(#f)

static int fail(const char *what) {
    fprintf(stderr, "fmu_loop: %s failed\n", what);
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 7) return fail("usage: fmu_loop LIBRARY GUID N H VR_U1 VR_U2 VR_OUT...");
    void *lib = dlopen(argv[1], RTLD_NOW);
    if (!lib) return fail(dlerror());
    LOAD(fmi2Instantiate); LOAD(fmi2SetupExperiment); LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode); LOAD(fmi2SetReal); LOAD(fmi2GetReal);
    LOAD(fmi2DoStep); LOAD(fmi2FreeInstance);
    const long n = atol(argv[3]);
    const double h = atof(argv[4]);
    const fmi2ValueReference u_vr[2] = {(fmi2ValueReference)atoi(argv[5]),
                                        (fmi2ValueReference)atoi(argv[6])};
    const size_t n_out = (size_t)(argc - 7);
    fmi2ValueReference y_vr[16];
    double u[2], y[16], checksum = 0.0;
    for (size_t i = 0; i < n_out && i < 16; i++) y_vr[i] = (fmi2ValueReference)atoi(argv[7 + i]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[2], "", &cb, 0, 0);
    if (!c) return fail("fmi2Instantiate");
    if (fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) || fmi2EnterInitializationMode(c) ||
        fmi2ExitInitializationMode(c))
        return fail("initialization");
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; k++) {
        u[0] = 1e-3 * (double)(k % 100); /* inputs that change, as a controller's do */
        u[1] = -u[0];
        if (fmi2SetReal(c, u_vr, 2, u) || fmi2GetReal(c, y_vr, n_out, y) ||
            fmi2DoStep(c, (double)k * h, h, fmi2True))
            return fail("stepping");
        checksum += y[0];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    printf("%.6f %.17g\n", 1e6 * seconds / (double)n, checksum);
    fmi2FreeInstance(c);
    return 0;
}
