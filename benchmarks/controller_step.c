/* Times the controller FMU's sample (set length and contraction_ref, fmi3DoStep, get the
 * command) over a recorded run, and its peak resident memory.
 *
 * usage: controller_step LIBRARY TOKEN VR_LENGTH VR_REF VR_COMMAND INPUTS N
 *   INPUTS: a text file of "length contraction_ref" lines (one per sample), replayed in a
 *   loop until N samples have run (the FMU's time goes on).
 * prints: "STEPS N P50_NS P99_NS RSS_1E3_KB RSS_END_KB SUM" (RSS: peak resident set after
 *   1000 samples and after N; the timing array is allocated and touched before the first).
 * The sample is that of sample_timing.h (the monotonic clock unless -DSAMPLE_CLOCK). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sample_timing.h"

/* peak resident set [kB] of this process image (VmHWM: getrusage's ru_maxrss would carry
 * the peak of the process before execve, e.g. a Python parent's) */
static long peak_rss_kb(void) {
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, "VmHWM:", 6) == 0) kb = atol(line + 6);
    if (f) fclose(f);
    return kb;
}

int main(int argc, char **argv) {
    if (argc != 8) return 2;
    int n = atoi(argv[7]);
    if (n < 1000) return 2;
    FILE *f = fopen(argv[6], "r");
    if (!f) return 3;
    int m = 0, cap = 4096;
    double *rec = malloc((size_t)cap * 2 * sizeof *rec);
    while (rec && m < cap && fscanf(f, "%lf %lf", &rec[2 * m], &rec[2 * m + 1]) == 2) m++;
    fclose(f);
    if (!rec || m < 1) return 3;
    double *ns = malloc((size_t)n * sizeof *ns);
    if (!ns) return 5;
    for (int k = 0; k < n; k++) ns[k] = -1.0;   /* resident before the first step (a memset
                                                  of 0 may become a lazily mapped calloc) */
    cs_fmu c;
    if (cs_load(&c, 3, argv[1])) return 3;
    if (cs_instantiate(&c, "c", argv[2], NULL) || cs_initialize(&c)) return 4;
    const unsigned vin[2] = {(unsigned)atoi(argv[3]), (unsigned)atoi(argv[4])};
    const unsigned vout = (unsigned)atoi(argv[5]);
    double t = 0.0, sum = 0.0;
    long rss1 = 0;
    for (int k = 0; k < n; k++) {
        double u;
        if (timed_sample(&c, vin, &rec[2 * (k % m)], vout, t, 0.2, &u, &ns[k])) return 6;
        t = (double)(k + 1) * 0.2;
        sum += u;
        if (k + 1 == 1000) rss1 = peak_rss_kb();
    }
    long rss2 = peak_rss_kb();
    shell_sort(ns, n);
    printf("STEPS %d %.0f %.0f %ld %ld %.17g\n", n, ns[n / 2], ns[(int)(n * 0.99)], rss1, rss2,
           sum);
    free(ns);
    free(rec);
    cs_finish(&c);
    return 0;
}
