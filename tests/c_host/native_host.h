/* The body of the minimal FMI 3.0 and FMI 2.0 hosts (non-Python processes) for the native
 * tcp-muscle FMU, native_host3.c and host2.c: one program for both versions, through
 * me_fmu.h.
 *
 * usage: HOST FMU_DIR MODEL_ID TOKEN me|cs T_END DT P_VR P F_VR F VR...
 *   Loads FMU_DIR/binaries/<platform folder>/MODEL_ID.so, checks that a wrong instantiation
 *   token (FMI 2.0: GUID) is refused (NULL and a log message), sets P_heat and F_load, and runs
 *   Model Exchange (the event iteration of the standard until no update is needed, then
 *   Continuous-Time Mode with explicit Euler and CompletedIntegratorStep) or Co-Simulation
 *   (DoStep; FMI 3.0: its output flags and lastSuccessfulTime checked), every output flag
 *   pre-filled with the wrong value, and prints the VRs' values at T_END.
 * Output: LOG ..., RESULT vr<k>=V ..., DONE ok|failed. Exit status 0 when all checks hold. */
#ifndef TCPM_NATIVE_HOST_H
#define TCPM_NATIVE_HOST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "me_fmu.h"

#define FAIL(...) do { printf("FAIL " __VA_ARGS__); printf("\nDONE failed\n"); return 1; } while (0)

/* FMI 3.0 fmi3DoStep from t to t_next with every output flag pre-filled wrong: NULL, or what
 * the FMU got wrong. */
static const char *checked_step3(me_fmu *m, double t, double t_next, double *last) {
    fmi3Boolean ev = fmi3True, term = fmi3True, early = fmi3True;
    *last = -1.0;
    if (m->cs.step3(m->cs.inst, t, t_next - t, fmi3True, &ev, &term, &early, last) != fmi3OK)
        return "fmi3DoStep did not answer OK";
    if (ev || term || early || fabs(*last - t_next) > 1e-9 * t_next)
        return "fmi3DoStep left a flag wrong";
    return NULL;
}

/* The host for FMI `version`, its binaries in FMU_DIR/binaries/`platform`. */
static int native_host_main(int argc, char **argv, int version, const char *platform) {
    if (argc < 11) {
        fprintf(stderr, "usage: %s DIR MODEL_ID %s me|cs T_END DT P_VR P F_VR F VR...\n",
                argv[0], version == 3 ? "TOKEN" : "GUID");
        return 2;
    }
    const char *dir = argv[1], *mid = argv[2], *token = argv[3];
    int me = !strcmp(argv[4], "me");
    double t_end = atof(argv[5]), dt = atof(argv[6]);
    const unsigned in_vr[2] = {(unsigned)atoi(argv[7]), (unsigned)atoi(argv[9])};
    const double in_val[2] = {atof(argv[8]), atof(argv[10])};
    char so[4096];
    snprintf(so, sizeof so, "%s/binaries/%s/%s.so", dir, platform, mid);
    me_fmu m;
    if (me_load(&m, version, so)) FAIL("loading %s", so);

    int before = cs_n_logs;   /* a wrong token is refused with a message */
    if (!me_instantiate(&m, "bad", "{00000000-0000-0000-0000-000000000000}", dir)
        || cs_n_logs == before)
        FAIL("a wrong instantiation token was accepted silently");

    if (me ? me_instantiate(&m, "i", token, dir) : cs_instantiate(&m.cs, "i", token, dir))
        FAIL("instantiation returned NULL");
    if (cs_set(&m.cs, in_vr, 2, in_val)) FAIL("setting P_heat and F_load");
    if (cs_initialize_until(&m.cs, 1, t_end)) FAIL("initialisation");
    int n_steps = (int)floor(t_end / dt + 0.5);
    if (me) {
        const char *why = me_enter_continuous_time(&m);
        if (why) FAIL("%s", why);
        for (int k = 0; k < n_steps; k++) {
            int enter, term, st = me_euler_step(&m, 1, (k + 1) * dt, dt, &enter, &term);
            if (st != 0) FAIL("Euler step %d -> %d", k, st);
            if (enter || term) FAIL("CompletedIntegratorStep left a flag wrong");
        }
    } else {
        double t = 0.0, last = -1.0;
        for (int k = 0; k < n_steps; k++) {
            double t_next = (k + 1) * dt;
            const char *why = version == 3 ? checked_step3(&m, t, t_next, &last)
                              : cs_step(&m.cs, t, dt) ? "fmi2DoStep did not answer OK" : NULL;
            if (why) FAIL("%s (t %g, lastSuccessfulTime %g)", why, t_next, last);
            t = t_next;
        }
    }
    printf("RESULT");
    for (int i = 11; i < argc; i++) {
        unsigned vr = (unsigned)atoi(argv[i]);
        double v;
        if (cs_get(&m.cs, &vr, 1, &v)) FAIL("getting vr %u", vr);
        printf(" vr%u=%.17g", vr, v);
    }
    printf("\n");
    if (cs_finish(&m.cs)) FAIL("terminate");
    printf("DONE ok\n");
    return 0;
}

#endif
