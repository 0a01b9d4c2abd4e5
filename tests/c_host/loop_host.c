/* The closed loop of two Co-Simulation FMUs in C (FMI 3.0 or 2.0, both of one version): the
 * native muscle FMU under the controller FMU, Gauss-Seidel (measure, control, apply) as
 * tcp-muscle track runs it. The same source builds for Linux and Windows (cs_fmu.h loads the
 * libraries), so a cross-compiled host drives every platform's binaries through the same calls.
 *
 * usage: loop_host 3|2 MUSCLE_LIB MUSCLE_TOKEN MUSCLE_RESOURCES CTRL_LIB CTRL_TOKEN
 *                  VR_M_P VR_M_F VR_M_TAMB VR_M_L VR_M_T VR_C_L VR_C_REF VR_C_P
 *                  T_END DT T_SWITCH R0 R1 F T_AMB
 *   MUSCLE_RESOURCES "-" passes none. The muscle's F_load = F [N] and T_amb = T_AMB [K] are
 *   set before initialisation; per step of DT from t: the controller's length (the muscle's at
 *   t) and contraction_ref (R0 before T_SWITCH, R1 from it), a controller step, its P_heat to
 *   the muscle, a muscle step.
 * Output: "ROW t P_heat length(t + DT) T(t + DT)" per step (%.17g), then "DONE ok", or
 *   "FAIL ..." and exit status 1. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../../benchmarks/cs_fmu.h"

#define FAIL(...) do { printf("FAIL " __VA_ARGS__); printf("\n"); return 1; } while (0)

int main(int argc, char **argv) {
    if (argc != 22) FAIL("usage: see the source (%d arguments)", argc - 1);
    int v = atoi(argv[1]);
    cs_fmu m, c;
    if (cs_load(&m, v, argv[2]) || cs_load(&c, v, argv[5])) return 1;
    unsigned vr[8];
    for (int i = 0; i < 8; i++) vr[i] = (unsigned)strtoul(argv[7 + i], NULL, 10);
    const unsigned M_P = vr[0], M_L = vr[3], M_T = vr[4], C_P = vr[7];
    double t_end = atof(argv[15]), dt = atof(argv[16]), t_sw = atof(argv[17]);
    double r0 = atof(argv[18]), r1 = atof(argv[19]), F = atof(argv[20]), Ta = atof(argv[21]);
    const char *res = strcmp(argv[4], "-") ? argv[4] : NULL;
    if (cs_instantiate(&m, "muscle", argv[3], res)) FAIL("muscle instantiation");
    if (cs_instantiate(&c, "controller", argv[6], NULL)) FAIL("controller instantiation");
    const unsigned mvr[2] = {vr[1], vr[2]}, cin[2] = {vr[5], vr[6]};
    const double mv[2] = {F, Ta};
    if (cs_set(&m, mvr, 2, mv)) FAIL("set the muscle's F_load and T_amb");
    if (cs_initialize(&m)) FAIL("muscle initialisation");
    if (cs_initialize(&c)) FAIL("controller initialisation");
    double length, T, P;
    if (cs_get(&m, &M_L, 1, &length)) FAIL("get length");
    long n = (long)floor(t_end / dt + 0.5);
    for (long k = 0; k < n; k++) {
        double t = (double)k * dt, in[2] = {length, t < t_sw - 1e-9 ? r0 : r1};
        if (cs_set(&c, cin, 2, in)) FAIL("set the controller's inputs at %g", t);
        if (cs_step(&c, t, dt)) FAIL("controller step at %g", t);
        if (cs_get(&c, &C_P, 1, &P) || !isfinite(P)) FAIL("command at %g", t);
        if (cs_set(&m, &M_P, 1, &P)) FAIL("set P_heat at %g", t);
        if (cs_step(&m, t, dt)) FAIL("muscle step at %g", t);
        if (cs_get(&m, &M_L, 1, &length) || cs_get(&m, &M_T, 1, &T))
            FAIL("muscle outputs at %g", t);
        printf("ROW %.17g %.17g %.17g %.17g\n", t, P, length, T);
    }
    if (cs_finish(&c) || cs_finish(&m)) FAIL("terminate");
    printf("DONE ok\n");
    fflush(stdout);
    return 0;
}
