/*
 * A C driver of the controller FMU (FMI 3.0 Co-Simulation): N samples of a varying measured
 * length and reference, each set inputs + fmi3DoStep + get the command.
 *
 * usage: controller_driver LIBRARY TOKEN VR_LENGTH VR_REF VR_COMMAND N
 * Output: "STEPS n p50_ns p99_ns checksum" (the time of one sample, from the monotonic clock).
 * Run under valgrind, the heap allocations it reports do not grow with N when a step allocates
 * nothing.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "cs_fmu.h"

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
    cs_fmu c;
    if (cs_load(&c, 3, argv[1])) return 3;
    if (cs_instantiate(&c, "c", argv[2], NULL) || cs_initialize(&c)) return 4;
    const unsigned vin[2] = {(unsigned)atoi(argv[3]), (unsigned)atoi(argv[4])};
    const unsigned vout[1] = {(unsigned)atoi(argv[5])};
    int n = atoi(argv[6]);
    double *ns = malloc((size_t)n * sizeof *ns), t = 0.0, sum = 0.0;
    if (!ns) return 5;
    for (int k = 0; k < n; k++) {
        double in[2] = {0.1 * (1 - 0.03 * (0.5 + 0.5 * sin(k * 0.01))),
                        0.02 + 0.02 * sin(k * 0.003)};
        struct timespec a, b;
        double u;
        clock_gettime(CLOCK_MONOTONIC, &a);
        if (cs_set(&c, vin, 2, in) || cs_step(&c, t, 0.2) || cs_get(&c, vout, 1, &u)) return 6;
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[k] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
        t += 0.2;
        sum += u;
    }
    shell_sort(ns, n);
    printf("STEPS %d %.0f %.0f %.17g\n", n, ns[n / 2], ns[(int)(n * 0.99)], sum);
    free(ns);
    cs_finish(&c);
    return 0;
}
