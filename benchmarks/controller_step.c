/* Times the controller FMU's sample (set length and contraction_ref, fmi3DoStep, get the
 * command) over a recorded run, and its peak resident memory.
 *
 * usage: controller_step LIBRARY TOKEN VR_LENGTH VR_REF VR_COMMAND INPUTS N
 *   INPUTS: a text file of "length contraction_ref" lines (one per sample), replayed in a
 *   loop until N samples have run (the FMU's time goes on).
 * prints: "STEPS N P50_NS P99_NS RSS_1E3_KB RSS_END_KB SUM" (RSS: peak resident set after
 *   1000 samples and after N; the timing array is allocated and touched before the first). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <dlfcn.h>
#include "fmi3Functions.h"

static void shell_sort(double *a, int n) {
    for (int gap = n / 2; gap > 0; gap /= 2)
        for (int i = gap; i < n; i++) {
            double x = a[i];
            int j = i;
            for (; j >= gap && a[j - gap] > x; j -= gap) a[j] = a[j - gap];
            a[j] = x;
        }
}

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
    double t = 0.0, sum = 0.0;
    long rss1 = 0;
    for (int k = 0; k < n; k++) {
        const double *in = &rec[2 * (k % m)];
        struct timespec a, b;
        fmi3Boolean e1, e2, e3;
        double last, u;
        clock_gettime(CLOCK_MONOTONIC, &a);
        if (set(c, vin, 2, in, 2) != fmi3OK || step(c, t, 0.2, 1, &e1, &e2, &e3, &last) != fmi3OK
            || get(c, vout, 1, &u, 1) != fmi3OK)
            return 6;
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns[k] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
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
    fr(c);
    return 0;
}
