/*
 * Minimal FMI 2.0 host (a non-Python process) for the native tcp-muscle FMU.
 * Build: cc -I<fmi2 headers> host2.c -ldl -lm
 *
 * usage: host2 FMU_DIR MODEL_ID GUID me|cs T_END DT P_VR P F_VR F VR...
 *   Sets P_heat and F_load, runs Model Exchange (fmi2NewDiscreteStates until no new discrete
 *   states are needed, every fmi2EventInfo field pre-filled with the wrong value, then
 *   Continuous-Time Mode with explicit Euler and fmi2CompletedIntegratorStep) or Co-Simulation
 *   (fmi2DoStep), and prints the VRs' values at T_END. A wrong GUID must be refused.
 * Output: LOG ..., RESULT vr<k>=V ..., DONE ok|failed. Exit status 0 when all checks hold.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static int n_logs = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)name;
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
#define OK(call) do { fmi2Status s_ = (call); if (s_ != fmi2OK) FAIL("%s -> %d", #call, s_); } while (0)

int main(int argc, char **argv) {
    if (argc < 11) {
        fprintf(stderr, "usage: %s DIR MODEL_ID GUID me|cs T_END DT P_VR P F_VR F VR...\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *mid = argv[2], *guid = argv[3];
    int me = !strcmp(argv[4], "me");
    double t_end = atof(argv[5]), dt = atof(argv[6]);
    fmi2ValueReference in_vr[2] = {(fmi2ValueReference)atoi(argv[7]),
                                   (fmi2ValueReference)atoi(argv[9])};
    double in_val[2] = {atof(argv[8]), atof(argv[10])};
    char so[4096];
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", dir, mid);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) FAIL("dlopen %s", dlerror());
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *freeInstance = sym(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enterInit = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exitInit = sym(lib, "fmi2ExitInitializationMode");
    fmi2NewDiscreteStatesTYPE *newDiscrete = sym(lib, "fmi2NewDiscreteStates");
    fmi2EnterContinuousTimeModeTYPE *enterCT = sym(lib, "fmi2EnterContinuousTimeMode");
    fmi2CompletedIntegratorStepTYPE *completed = sym(lib, "fmi2CompletedIntegratorStep");
    fmi2GetContinuousStatesTYPE *getX = sym(lib, "fmi2GetContinuousStates");
    fmi2SetContinuousStatesTYPE *setX = sym(lib, "fmi2SetContinuousStates");
    fmi2GetDerivativesTYPE *getDx = sym(lib, "fmi2GetDerivatives");
    fmi2SetTimeTYPE *setTime = sym(lib, "fmi2SetTime");
    fmi2SetRealTYPE *setR = sym(lib, "fmi2SetReal");
    fmi2GetRealTYPE *getR = sym(lib, "fmi2GetReal");
    fmi2DoStepTYPE *doStep = sym(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = sym(lib, "fmi2Terminate");

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int before = n_logs;
    fmi2Component bad = instantiate("bad", fmi2ModelExchange,
                                    "{00000000-0000-0000-0000-000000000000}", dir, &cb,
                                    fmi2False, fmi2False);
    if (bad || n_logs == before) FAIL("a wrong GUID was accepted silently");

    fmi2Component s = instantiate("i", me ? fmi2ModelExchange : fmi2CoSimulation, guid, dir,
                                  &cb, fmi2False, fmi2False);
    if (!s) FAIL("instantiation returned NULL");
    OK(setR(s, in_vr, 2, in_val));
    OK(setup(s, fmi2False, 0.0, 0.0, fmi2True, t_end));
    OK(enterInit(s));
    OK(exitInit(s));
    double t = 0.0;
    int n_steps = (int)floor(t_end / dt + 0.5);
    if (me) {
        int iterations = 0;
        fmi2EventInfo info;
        do {
            info.newDiscreteStatesNeeded = 2;   /* neither true nor false */
            info.terminateSimulation = fmi2True;
            info.nominalsOfContinuousStatesChanged = fmi2True;
            info.valuesOfContinuousStatesChanged = fmi2True;
            info.nextEventTimeDefined = fmi2True;
            info.nextEventTime = -1.0;
            OK(newDiscrete(s, &info));
            if (info.newDiscreteStatesNeeded > 1 || info.terminateSimulation
                || info.nominalsOfContinuousStatesChanged || info.valuesOfContinuousStatesChanged
                || info.nextEventTimeDefined)
                FAIL("fmi2NewDiscreteStates left a field unwritten or wrong");
            if (++iterations > 100) FAIL("the event iteration does not end");
        } while (info.newDiscreteStatesNeeded);
        OK(enterCT(s));
        for (int k = 0; k < n_steps; k++) {
            double x, dx;
            OK(getX(s, &x, 1));
            OK(getDx(s, &dx, 1));
            t = (k + 1) * dt;
            x += dt * dx;
            OK(setTime(s, t));
            OK(setX(s, &x, 1));
            fmi2Boolean enter = fmi2True, term = fmi2True;
            OK(completed(s, fmi2True, &enter, &term));
            if (enter || term) FAIL("fmi2CompletedIntegratorStep left a flag wrong");
        }
    } else {
        for (int k = 0; k < n_steps; k++) {
            OK(doStep(s, t, dt, fmi2True));
            t = (k + 1) * dt;
        }
    }
    printf("RESULT");
    for (int i = 11; i < argc; i++) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[i]);
        double v;
        OK(getR(s, &vr, 1, &v));
        printf(" vr%u=%.17g", vr, v);
    }
    printf("\n");
    OK(terminate(s));
    freeInstance(s);
    printf("DONE ok\n");
    return 0;
}
