/*
 * A portable FMI 3.0 / FMI 2.0 host for the native tcp-muscle FMU: the same source is compiled
 * for Linux (x86_64, aarch64, run under qemu-aarch64) and Windows (run under wine), so that every
 * binary of one FMU is driven through exactly the same calls.
 *
 * usage: portable_host LIBRARY TOKEN 3|2 me|cs T_END DT T_OFF P F
 *   Loads LIBRARY (dlopen or LoadLibrary), instantiates with TOKEN, sets P_heat = P and
 *   F_load = F, runs a heating (t < T_OFF) and cooling (P_heat = 0) run to T_END: Co-Simulation
 *   by DoStep of DT, Model Exchange by explicit Euler with step DT (the standard's event loop at
 *   the start). Value references are read from the environment variables VR_P, VR_F, VR_T and
 *   VR_L (the caller takes them from modelDescription.xml); FMU_RESOURCES, if set, is the
 *   resource path (FMI 3.0: a directory; FMI 2.0: its file: URI).
 * The FMU is loaded and driven through me_fmu.h (both versions, both interfaces).
 * Output: one line "ROW t T length" per step (%.17g), then "DONE ok" or "FAIL ..." and exit
 *   status 1. When the FMU ends the simulation (Model Exchange: terminateSimulation from
 *   CompletedIntegratorStep, at the limit of the model's range), "TERMINATED t" and the run
 *   stops there ("DONE ok").
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "me_fmu.h"

#define FAIL(...) do { printf("FAIL " __VA_ARGS__); printf("\n"); return 1; } while (0)

static unsigned env_vr(const char *name) {
    const char *v = getenv(name);
    if (!v) {
        printf("FAIL environment variable %s not set\n", name);
        exit(1);
    }
    return (unsigned)strtoul(v, NULL, 10);
}

static int run(me_fmu *m, const char *token, int me, double t_end, double dt, double t_off,
               double P, double F, const unsigned vr[4]) {
    const char *res = getenv("FMU_RESOURCES");
    if (me ? me_instantiate(m, "x", token, res) : cs_instantiate(&m->cs, "x", token, res))
        FAIL("instantiation returned NULL");
    const unsigned in[2] = {vr[0], vr[1]}, out[2] = {vr[2], vr[3]};
    double u[2] = {P, F}, y[2];
    if (cs_set(&m->cs, in, 2, u)) FAIL("set inputs");
    if (cs_initialize_until(&m->cs, 1, t_end)) FAIL("init");
    if (me) {
        const char *why = me_enter_continuous_time(m);
        if (why) FAIL("%s", why);
    }
    long n = (long)floor(t_end / dt + 0.5);
    for (long k = 0; k < n; k++) {
        double t = k * dt;
        u[0] = t < t_off ? P : 0.0;
        if (cs_set(&m->cs, in, 1, u)) FAIL("set P at t = %g", t);
        if (me) {
            int enter, term;
            if (me_euler_step(m, 1, (k + 1) * dt, dt, &enter, &term) > 1)
                FAIL("Euler step at t = %g", t);
            if (term) {
                printf("TERMINATED %.17g\n", (k + 1) * dt);
                break;
            }
        } else if (cs_step(&m->cs, t, dt)) {
            FAIL("step at %g", t);
        }
        if (cs_get(&m->cs, out, 2, y)) FAIL("get outputs at t = %g", t);
        printf("ROW %.17g %.17g %.17g\n", (k + 1) * dt, y[0], y[1]);
    }
    if (cs_finish(&m->cs)) FAIL("terminate");
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 10) {
        fprintf(stderr, "usage: %s LIBRARY TOKEN 3|2 me|cs T_END DT T_OFF P F\n", argv[0]);
        return 2;
    }
    me_fmu m;
    if (me_load(&m, atoi(argv[3]), argv[1])) return 1;
    int me = !strcmp(argv[4], "me");
    unsigned vr[4] = {env_vr("VR_P"), env_vr("VR_F"), env_vr("VR_T"), env_vr("VR_L")};
    double t_end = atof(argv[5]), dt = atof(argv[6]), t_off = atof(argv[7]);
    double P = atof(argv[8]), F = atof(argv[9]);
    int rc = run(&m, argv[2], me, t_end, dt, t_off, P, F, vr);
    if (rc == 0) printf("DONE ok\n");
    fflush(stdout);
    return rc;
}
