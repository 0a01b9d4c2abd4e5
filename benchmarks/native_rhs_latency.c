/* The benchmark's C driver of the native FMU's thermal right-hand side alone (gen_rhs of the
 * FMU's generated sources/tcpm_gen.c, linked in): its latency (each call's temperature
 * depends on the last call's derivative, so the calls run one after the other) and its
 * throughput (independent calls), in ns per call, the fastest of 200 repeats of 20000 calls.
 * usage: native_rhs_latency DENSITY SPECIFIC_HEAT H_CONV SURFACE_FACTOR
 * Prints "RHS_LATENCY_NS <ns>" and "RHS_THROUGHPUT_NS <ns>". */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "tcpm_gen.h"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 5) return 2;
    double x[2] = {350.0, 349.5}, u = 1.0, Ta = 298.15, c = 0.0, v[7] = {0};
    double th[4], el[3] = {10.0, 0.0, 0.0};
    for (int i = 0; i < 4; i++) th[i] = atof(argv[1 + i]);
    const double *arg[16] = {x, &u, &Ta, &c, th, el};
    double *res[16] = {v};
    long long iw[64];
    double w[1024], sink = 0.0, lat = 1e9, thr = 1e9;
    const int n = 20000;
    for (int r = 0; r < 200; r++) {
        double t0 = now();
        for (int i = 0; i < n; i++) {   /* the next state waits for this derivative */
            x[0] = 340.0 + 1e-6 * i + 1e-30 * v[0];
            x[1] = x[0] - 0.5;
            gen_rhs(arg, res, iw, w, 0);
        }
        double t1 = now();
        for (int i = 0; i < n; i++) {   /* independent calls */
            x[0] = 340.0 + 1e-6 * i;
            x[1] = x[0] - 0.5;
            gen_rhs(arg, res, iw, w, 0);
            sink += v[0];
        }
        double t2 = now();
        if ((t1 - t0) / n < lat) lat = (t1 - t0) / n;
        if ((t2 - t1) / n < thr) thr = (t2 - t1) / n;
    }
    printf("RHS_LATENCY_NS %.6g\nRHS_THROUGHPUT_NS %.6g\nSINK %g\n", lat * 1e9, thr * 1e9,
           sink + v[0]);
    return 0;
}
