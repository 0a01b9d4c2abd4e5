/* The benchmark's C driver: the FMU cycle of a Model Exchange FMI 3.0 binary measured in C
 * (no interpreter between the caller and the FMU).
 * usage: native_cycle SO MODEL_TOKEN RESOURCES N VR_OUT...
 * Each cycle sets a new T (fmi3SetTime, fmi3SetContinuousStates; with two thermal nodes the
 * surface 0.5 K below the core), gets the derivatives and reads all outputs. Prints "CYCLE_NS <median over 5 repeats of N cycles>". */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi3Functions.h"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc < 6) return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("DLOPEN %s\n", dlerror()); return 3; }
#define SYM(T, name) T *name = (T *)dlsym(lib, #name); if (!name) return 4
    SYM(fmi3InstantiateModelExchangeTYPE, fmi3InstantiateModelExchange);
    SYM(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode);
    SYM(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode);
    SYM(fmi3EnterContinuousTimeModeTYPE, fmi3EnterContinuousTimeMode);
    SYM(fmi3SetTimeTYPE, fmi3SetTime);
    SYM(fmi3SetContinuousStatesTYPE, fmi3SetContinuousStates);
    SYM(fmi3GetContinuousStateDerivativesTYPE, fmi3GetContinuousStateDerivatives);
    SYM(fmi3GetFloat64TYPE, fmi3GetFloat64);
    SYM(fmi3FreeInstanceTYPE, fmi3FreeInstance);
    SYM(fmi3GetNumberOfContinuousStatesTYPE, fmi3GetNumberOfContinuousStates);
    fmi3Instance s = fmi3InstantiateModelExchange("bench", argv[2], argv[3], fmi3False,
                                                  fmi3False, NULL, NULL);
    if (!s) { printf("INSTANTIATE failed\n"); return 5; }
    long n = atol(argv[4]);
    int nout = argc - 5;
    fmi3ValueReference vr[64];
    double y[64];
    for (int i = 0; i < nout && i < 64; i++) vr[i] = (fmi3ValueReference)atoi(argv[5 + i]);
    if (fmi3EnterInitializationMode(s, fmi3False, 0, 0, fmi3False, 0) || fmi3ExitInitializationMode(s)
        || fmi3EnterContinuousTimeMode(s)) return 6;
    size_t nx = 1;
    if (fmi3GetNumberOfContinuousStates(s, &nx) || nx < 1 || nx > 2) return 8;
    double reps[5], sink = 0.0;
    for (int r = 0; r < 5; r++) {
        double t0 = now();
        for (long i = 0; i < n; i++) {
            double x[2], dx[2];
            x[0] = 300.0 + 50.0 * (double)(i % 100) / 100.0 + 1e-3 * (double)i / n;
            x[1] = x[0] - 0.5;
            if (fmi3SetTime(s, 0.1 * i) || fmi3SetContinuousStates(s, x, nx)
                || fmi3GetContinuousStateDerivatives(s, dx, nx)
                || fmi3GetFloat64(s, vr, nout, y, nout)) { printf("CALL failed\n"); return 7; }
            sink += dx[0] + y[0];
        }
        reps[r] = (now() - t0) / n * 1e9;
    }
    qsort(reps, 5, sizeof reps[0], cmp);
    printf("CYCLE_NS %.6g\nSINK %g\n", reps[2], sink);
    fflush(stdout);
    _Exit(0);   /* skip exit-time destructors of the Python-backed binary */
}
