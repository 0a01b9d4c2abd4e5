/*
 * A C driver of the controller FMU (FMI 3.0 Co-Simulation): N samples of a varying measured
 * length and reference, each set inputs + fmi3DoStep + get the command.
 *
 * usage: controller_driver LIBRARY TOKEN VR_LENGTH VR_REF VR_COMMAND N
 * Output: "STEPS n p50_ns p99_ns checksum" (the time of one sample, from the monotonic clock).
 * Run under valgrind, the heap allocations it reports do not grow with N when a step allocates
 * nothing.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi3Functions.h"

/* in place (glibc's qsort may allocate, which would count against the FMU) */
static void shell_sort(double *a, int n) {
    for (int gap = n / 2; gap > 0; gap /= 2)
        for (int i = gap; i < n; i++) {
            double x = a[i];
            int j = i;
            for (; j >= gap && a[j - gap] > x; j -= gap) a[j] = a[j - gap];
            a[j] = x;
        }
}

int main(int argc, char **argv) {
    if (argc != 7) return 2;
    void *l = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!l) return 3;
    fmi3InstantiateCoSimulationTYPE *inst = dlsym(l, "fmi3InstantiateCoSimulation");
    fmi3EnterInitializationModeTYPE *ei = dlsym(l, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *xi = dlsym(l, "fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE *set = dlsym(l, "fmi3SetFloat64");
    fmi3GetFloat64TYPE *get = dlsym(l, "fmi3GetFloat64");
    fmi3DoStepTYPE *step = dlsym(l, "fmi3DoStep");
    fmi3FreeInstanceTYPE *fr = dlsym(l, "fmi3FreeInstance");
    fmi3Instance c = inst("c", argv[2], NULL, 0, 0, 0, 0, NULL, 0, NULL, NULL, NULL);
    if (!c || ei(c, 0, 0, 0.0, 0, 0) != fmi3OK || xi(c) != fmi3OK) return 4;
    fmi3ValueReference vin[2] = {(fmi3ValueReference)atoi(argv[3]),
                                 (fmi3ValueReference)atoi(argv[4])};
    fmi3ValueReference vout[1] = {(fmi3ValueReference)atoi(argv[5])};
    int n = atoi(argv[6]);
    double *ns = malloc((size_t)n * sizeof *ns), t = 0.0, sum = 0.0;
    if (!ns) return 5;
    for (int k = 0; k < n; k++) {
        double in[2] = {0.1 * (1 - 0.03 * (0.5 + 0.5 * sin(k * 0.01))),
                        0.02 + 0.02 * sin(k * 0.003)};
        struct timespec a, b;
        fmi3Boolean e1, e2, e3;
        double last, u;
        clock_gettime(CLOCK_MONOTONIC, &a);
        if (set(c, vin, 2, in, 2) != fmi3OK || step(c, t, 0.2, 1, &e1, &e2, &e3, &last) != fmi3OK
            || get(c, vout, 1, &u, 1) != fmi3OK)
            return 6;
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[k] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
        t += 0.2;
        sum += u;
    }
    shell_sort(ns, n);
    printf("STEPS %d %.0f %.0f %.17g\n", n, ns[n / 2], ns[(int)(n * 0.99)], sum);
    free(ns);
    fr(c);
    return 0;
}
