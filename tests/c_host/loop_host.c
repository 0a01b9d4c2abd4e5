/* The closed loop of two FMI 3.0 Co-Simulation FMUs in C: the native muscle FMU under the
 * controller FMU, Gauss-Seidel (measure, control, apply) as tcp-muscle track runs it.
 *
 * usage: loop_host MUSCLE_LIB MUSCLE_TOKEN MUSCLE_RESOURCES CTRL_LIB CTRL_TOKEN
 *                  VR_M_P VR_M_F VR_M_TAMB VR_M_L VR_M_T VR_C_L VR_C_REF VR_C_P
 *                  T_END DT T_SWITCH R0 R1 F T_AMB
 *   The muscle's F_load = F [N] and T_amb = T_AMB [K] are set before initialisation; per step
 *   of DT from t: the controller's length (the muscle's at t) and contraction_ref (R0 before
 *   T_SWITCH, R1 from it), a controller step, its P_heat to the muscle, a muscle step.
 * Output: "ROW t P_heat length(t + DT) T(t + DT)" per step (%.17g), then "DONE ok", or
 *   "FAIL ..." and exit status 1. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <dlfcn.h>

#include "fmi3Functions.h"

#define FAIL(...) do { printf("FAIL " __VA_ARGS__); printf("\n"); return 1; } while (0)

typedef struct {
    fmi3InstantiateCoSimulationTYPE *inst;
    fmi3EnterInitializationModeTYPE *enter;
    fmi3ExitInitializationModeTYPE *exit_;
    fmi3SetFloat64TYPE *set;
    fmi3GetFloat64TYPE *get;
    fmi3DoStepTYPE *step;
    fmi3TerminateTYPE *term;
    fmi3FreeInstanceTYPE *freei;
} api;

static int load(const char *path, api *a) {
    void *l = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!l) return 1;
    a->inst = (fmi3InstantiateCoSimulationTYPE *)dlsym(l, "fmi3InstantiateCoSimulation");
    a->enter = (fmi3EnterInitializationModeTYPE *)dlsym(l, "fmi3EnterInitializationMode");
    a->exit_ = (fmi3ExitInitializationModeTYPE *)dlsym(l, "fmi3ExitInitializationMode");
    a->set = (fmi3SetFloat64TYPE *)dlsym(l, "fmi3SetFloat64");
    a->get = (fmi3GetFloat64TYPE *)dlsym(l, "fmi3GetFloat64");
    a->step = (fmi3DoStepTYPE *)dlsym(l, "fmi3DoStep");
    a->term = (fmi3TerminateTYPE *)dlsym(l, "fmi3Terminate");
    a->freei = (fmi3FreeInstanceTYPE *)dlsym(l, "fmi3FreeInstance");
    return !(a->inst && a->enter && a->exit_ && a->set && a->get && a->step && a->term
             && a->freei);
}

static void logger(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e;
    printf("LOG %d %s %s\n", (int)s, c ? c : "", m ? m : "");
}

int main(int argc, char **argv) {
    if (argc != 21) FAIL("usage: see the source (%d arguments)", argc - 1);
    api m, c;
    if (load(argv[1], &m)) FAIL("cannot load the muscle FMU %s", argv[1]);
    if (load(argv[4], &c)) FAIL("cannot load the controller FMU %s", argv[4]);
    fmi3ValueReference vr[8];
    for (int i = 0; i < 8; i++) vr[i] = (fmi3ValueReference)strtoul(argv[6 + i], NULL, 10);
    const fmi3ValueReference M_P = vr[0], M_F = vr[1], M_TAMB = vr[2], M_L = vr[3], M_T = vr[4],
                             C_L = vr[5], C_REF = vr[6], C_P = vr[7];
    double t_end = atof(argv[14]), dt = atof(argv[15]), t_sw = atof(argv[16]);
    double r0 = atof(argv[17]), r1 = atof(argv[18]), F = atof(argv[19]), Ta = atof(argv[20]);
    fmi3Instance mi = m.inst("muscle", argv[2], argv[3], 0, 0, 0, 0, NULL, 0, NULL, logger,
                             NULL);
    fmi3Instance ci = c.inst("controller", argv[5], NULL, 0, 0, 0, 0, NULL, 0, NULL, logger,
                             NULL);
    if (!mi || !ci) FAIL("instantiation returned NULL");
    fmi3ValueReference mvr[2] = {M_F, M_TAMB};
    double mv[2] = {F, Ta};
    if (m.set(mi, mvr, 2, mv, 2) != fmi3OK) FAIL("set the muscle's F_load and T_amb");
    if (m.enter(mi, 0, 0.0, 0.0, 0, 0.0) != fmi3OK || m.exit_(mi) != fmi3OK)
        FAIL("muscle initialisation");
    if (c.enter(ci, 0, 0.0, 0.0, 0, 0.0) != fmi3OK || c.exit_(ci) != fmi3OK)
        FAIL("controller initialisation");
    double length, T, P;
    if (m.get(mi, &M_L, 1, &length, 1) != fmi3OK) FAIL("get length");
    long n = (long)floor(t_end / dt + 0.5);
    for (long k = 0; k < n; k++) {
        double t = (double)k * dt, in[2] = {length, t < t_sw - 1e-9 ? r0 : r1}, last;
        fmi3ValueReference cin[2] = {C_L, C_REF};
        fmi3Boolean e1, e2, e3;
        if (c.set(ci, cin, 2, in, 2) != fmi3OK) FAIL("set the controller's inputs at %g", t);
        if (c.step(ci, t, dt, 1, &e1, &e2, &e3, &last) != fmi3OK) FAIL("controller step %g", t);
        if (c.get(ci, &C_P, 1, &P, 1) != fmi3OK || !isfinite(P)) FAIL("command at %g", t);
        if (m.set(mi, &M_P, 1, &P, 1) != fmi3OK) FAIL("set P_heat at %g", t);
        if (m.step(mi, t, dt, 1, &e1, &e2, &e3, &last) != fmi3OK) FAIL("muscle step at %g", t);
        if (m.get(mi, &M_L, 1, &length, 1) != fmi3OK || m.get(mi, &M_T, 1, &T, 1) != fmi3OK)
            FAIL("muscle outputs at %g", t);
        printf("ROW %.17g %.17g %.17g %.17g\n", t, P, length, T);
    }
    if (c.term(ci) != fmi3OK || m.term(mi) != fmi3OK) FAIL("terminate");
    c.freei(ci);
    m.freei(mi);
    printf("DONE ok\n");
    return 0;
}
