/* The controller FMU's sample (set the measured length and the reference, one Co-Simulation
 * step, get the command), timed, and the sort for its percentiles: the controller FMU's C
 * drivers (benchmarks/controller_step.c, tests/c_host/controller_driver.c) time the same calls
 * through this file. */
#ifndef TCPM_SAMPLE_TIMING_H
#define TCPM_SAMPLE_TIMING_H

#include <time.h>

#include "cs_fmu.h"

/* the clock a sample is timed by; -DSAMPLE_CLOCK=CLOCK_THREAD_CPUTIME_ID: the thread's CPU
 * time, which leaves out another process's time slice on a loaded machine */
#ifndef SAMPLE_CLOCK
#define SAMPLE_CLOCK CLOCK_MONOTONIC
#endif

/* One sample from t of dt: the inputs vin[0], vin[1] set to in[0], in[1], a step, the output
 * vout into *u; its time [ns] into *ns. 0 when every call answered OK. */
static inline int timed_sample(cs_fmu *c, const unsigned vin[2], const double in[2],
                               unsigned vout, double t, double dt, double *u, double *ns) {
    struct timespec a, b;
    clock_gettime(SAMPLE_CLOCK, &a);
    int bad = cs_set(c, vin, 2, in) || cs_step(c, t, dt) || cs_get(c, &vout, 1, u);
    clock_gettime(SAMPLE_CLOCK, &b);
    *ns = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
    return bad;
}

/* Sorts a[0..n) in place (glibc's qsort may allocate, which would count against the FMU). */
static inline void shell_sort(double *a, int n) {
    for (int gap = n / 2; gap > 0; gap /= 2)
        for (int i = gap; i < n; i++) {
            double x = a[i];
            int j = i;
            for (; j >= gap && a[j - gap] > x; j -= gap) a[j] = a[j - gap];
            a[j] = x;
        }
}

#endif
