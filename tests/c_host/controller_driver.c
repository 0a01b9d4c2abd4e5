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

#include "../../benchmarks/sample_timing.h"

int main(int argc, char **argv) {
    if (argc != 7) return 2;
    cs_fmu c;
    if (cs_load(&c, 3, argv[1])) return 3;
    if (cs_instantiate(&c, "c", argv[2], NULL) || cs_initialize(&c)) return 4;
    const unsigned vin[2] = {(unsigned)atoi(argv[3]), (unsigned)atoi(argv[4])};
    const unsigned vout = (unsigned)atoi(argv[5]);
    int n = atoi(argv[6]);
    double *ns = malloc((size_t)n * sizeof *ns), t = 0.0, sum = 0.0;
    if (!ns) return 5;
    for (int k = 0; k < n; k++) {
        double in[2] = {0.1 * (1 - 0.03 * (0.5 + 0.5 * sin(k * 0.01))),
                        0.02 + 0.02 * sin(k * 0.003)};
        double u;
        if (timed_sample(&c, vin, in, vout, t, 0.2, &u, &ns[k])) return 6;
        t += 0.2;
        sum += u;
    }
    shell_sort(ns, n);
    printf("STEPS %d %.0f %.0f %.17g\n", n, ns[n / 2], ns[(int)(n * 0.99)], sum);
    free(ns);
    cs_finish(&c);
    return 0;
}
