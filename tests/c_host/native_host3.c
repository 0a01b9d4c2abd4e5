/*
 * Minimal FMI 3.0 host (a non-Python process) for the native tcp-muscle FMU.
 * Build: cc -I<fmi3 headers> native_host3.c -ldl
 *
 * usage: native_host3 FMU_DIR MODEL_ID TOKEN me|cs T_END DT P_VR P F_VR F VR...
 *   Sets P_heat and F_load, runs Model Exchange (the event loop of the standard:
 *   fmi3UpdateDiscreteStates until no update is needed, then Continuous-Time Mode with explicit
 *   Euler and fmi3CompletedIntegratorStep) or Co-Simulation (fmi3DoStep), every output flag
 *   pre-filled with the wrong value, and prints the VRs' values at T_END.
 * Also checks that a wrong instantiation token is refused (NULL and a log message).
 * Output: LOG ..., RESULT vr<k>=V ..., DONE ok|failed. Exit status 0 when all checks hold.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static int n_logs = 0;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)env;
    n_logs++;
    printf("LOG status=%d category=%s msg=%s\n", (int)status, category ? category : "",
           message ? message : "");
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        printf("MISSING %s\nDONE failed\n", name);
        exit(3);
    }
    return f;
}

#define FAIL(...) do { printf("FAIL " __VA_ARGS__); printf("\nDONE failed\n"); return 1; } while (0)
#define OK(call) do { fmi3Status s_ = (call); if (s_ != fmi3OK) FAIL("%s -> %d", #call, s_); } while (0)

int main(int argc, char **argv) {
    if (argc < 11) {
        fprintf(stderr, "usage: %s DIR MODEL_ID TOKEN me|cs T_END DT P_VR P F_VR F VR...\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *mid = argv[2], *token = argv[3];
    int me = !strcmp(argv[4], "me");
    double t_end = atof(argv[5]), dt = atof(argv[6]);
    fmi3ValueReference in_vr[2] = {(fmi3ValueReference)atoi(argv[7]),
                                   (fmi3ValueReference)atoi(argv[9])};
    double in_val[2] = {atof(argv[8]), atof(argv[10])};
    char so[4096];
    snprintf(so, sizeof so, "%s/binaries/x86_64-linux/%s.so", dir, mid);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) FAIL("dlopen %s", dlerror());
    fmi3InstantiateModelExchangeTYPE *instME = sym(lib, "fmi3InstantiateModelExchange");
    fmi3InstantiateCoSimulationTYPE *instCS = sym(lib, "fmi3InstantiateCoSimulation");
    fmi3FreeInstanceTYPE *freeInstance = sym(lib, "fmi3FreeInstance");
    fmi3EnterInitializationModeTYPE *enterInit = sym(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exitInit = sym(lib, "fmi3ExitInitializationMode");
    fmi3UpdateDiscreteStatesTYPE *update = sym(lib, "fmi3UpdateDiscreteStates");
    fmi3EnterContinuousTimeModeTYPE *enterCT = sym(lib, "fmi3EnterContinuousTimeMode");
    fmi3CompletedIntegratorStepTYPE *completed = sym(lib, "fmi3CompletedIntegratorStep");
    fmi3GetContinuousStatesTYPE *getX = sym(lib, "fmi3GetContinuousStates");
    fmi3SetContinuousStatesTYPE *setX = sym(lib, "fmi3SetContinuousStates");
    fmi3GetContinuousStateDerivativesTYPE *getDx = sym(lib, "fmi3GetContinuousStateDerivatives");
    fmi3SetTimeTYPE *setTime = sym(lib, "fmi3SetTime");
    fmi3SetFloat64TYPE *setF = sym(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE *getF = sym(lib, "fmi3GetFloat64");
    fmi3DoStepTYPE *doStep = sym(lib, "fmi3DoStep");
    fmi3TerminateTYPE *terminate = sym(lib, "fmi3Terminate");

    /* a wrong token is refused with a message */
    int before = n_logs;
    fmi3Instance bad = instME("bad", "{00000000-0000-0000-0000-000000000000}", dir, fmi3False,
                              fmi3False, NULL, logger);
    if (bad || n_logs == before) FAIL("a wrong instantiation token was accepted silently");

    fmi3Instance s = me ? instME("i", token, dir, fmi3False, fmi3False, NULL, logger)
                        : instCS("i", token, dir, fmi3False, fmi3False, fmi3False, fmi3False,
                                 NULL, 0, NULL, logger, NULL);
    if (!s) FAIL("instantiation returned NULL");
    OK(setF(s, in_vr, 2, in_val, 2));
    OK(enterInit(s, fmi3False, 0.0, 0.0, fmi3True, t_end));
    OK(exitInit(s));
    double t = 0.0;
    int n_steps = (int)floor(t_end / dt + 0.5);
    if (me) {
        int iterations = 0;
        fmi3Boolean need = fmi3True;
        while (need) {   /* the event iteration of the standard */
            fmi3Boolean term = fmi3True, nom = fmi3True, val = fmi3True, next = fmi3True;
            double next_t = -1.0;
            need = 2;   /* neither fmi3True nor fmi3False: detects an unwritten flag */
            OK(update(s, &need, &term, &nom, &val, &next, &next_t));
            if ((int)need > 1 || term || nom || val || next)
                FAIL("fmi3UpdateDiscreteStates left a flag unwritten or wrong");
            if (++iterations > 100) FAIL("the event iteration does not end");
        }
        OK(enterCT(s));
        for (int k = 0; k < n_steps; k++) {
            double x, dx;
            OK(getX(s, &x, 1));
            OK(getDx(s, &dx, 1));
            t = (k + 1) * dt;
            x += dt * dx;
            OK(setTime(s, t));
            OK(setX(s, &x, 1));
            fmi3Boolean enter = fmi3True, term = fmi3True;
            OK(completed(s, fmi3True, &enter, &term));
            if (enter || term) FAIL("fmi3CompletedIntegratorStep left a flag wrong");
        }
    } else {
        for (int k = 0; k < n_steps; k++) {
            fmi3Boolean ev = fmi3True, term = fmi3True, early = fmi3True;
            double last = -1.0;
            OK(doStep(s, t, dt, fmi3True, &ev, &term, &early, &last));
            t = (k + 1) * dt;
            if (ev || term || early || fabs(last - t) > 1e-9 * t)
                FAIL("fmi3DoStep left a flag wrong (lastSuccessfulTime %g, t %g)", last, t);
        }
    }
    printf("RESULT");
    for (int i = 11; i < argc; i++) {
        fmi3ValueReference vr = (fmi3ValueReference)atoi(argv[i]);
        double v;
        OK(getF(s, &vr, 1, &v, 1));
        printf(" vr%u=%.17g", vr, v);
    }
    printf("\n");
    OK(terminate(s));
    freeInstance(s);
    printf("DONE ok\n");
    return 0;
}
