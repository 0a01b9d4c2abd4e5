/*
 * Minimal FMI 3.0 Model-Exchange host (a non-Python process) for the patched
 * pythonfmu3 binary.  Build: cc -I<pythonfmu-export/src/fmi> host.c -ldl
 *
 * usage: host FMU_DIR MODEL_ID TOKEN [options]
 *   FMU_DIR           extracted FMU (binaries/x86_64-linux/MODEL_ID.so, resources/)
 *   --set VR=VALUE    fmi3SetFloat64 before initialization (repeatable)
 *   --get VR          output read with fmi3GetFloat64 at the end (repeatable)
 *   --t-end T         integration end time (default 1)
 *   --dt H            explicit Euler step (default 0.01)
 *   --runs N          instantiate/integrate/free cycles in one process (default 2)
 *   --trigger VR=VAL  in run 0, after integrating: set VR, then call the
 *                     derivatives and the --get outputs once; report statuses
 *   --expect MODE     ok | error | instantiate-fail (default ok)
 *
 * Output (one record a line): LOG status=S msg=...,  RUN n instantiated|NULL,
 * RESULT run=n t=T x0=X vr<k>=V ...,  TRIGGER run=n set=S der=S get=S,
 * STATUS call=NAME status=S (non-OK statuses only),  DONE ok|failed.
 * Exit status 0 when the expectation holds.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define MAXV 32

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    printf("LOG status=%d category=%s msg=", (int)status, category ? category : "");
    for (const char* p = message ? message : ""; *p; ++p) putchar(*p == '\n' ? '|' : *p);
    putchar('\n');
    fflush(stdout);
}

static void* sym(void* lib, const char* name)
{
    void* f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(3);
    }
    return f;
}

static int parse_pair(const char* s, fmi3ValueReference* vr, double* v)
{
    char* end;
    *vr = (fmi3ValueReference)strtoul(s, &end, 10);
    if (*end != '=') return 0;
    *v = strtod(end + 1, NULL);
    return 1;
}

int main(int argc, char** argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID TOKEN [options]\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *mid = argv[2], *token = argv[3], *expect = "ok";
    fmi3ValueReference set_vr[MAXV], get_vr[MAXV], trig_vr = 0;
    double set_val[MAXV], trig_val = 0.0, t_end = 1.0, dt = 0.01;
    int nset = 0, nget = 0, runs = 2, have_trigger = 0;
    for (int i = 4; i < argc; ++i) {
        const char* a = argv[i];
        const char* v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!v) { fprintf(stderr, "missing value for %s\n", a); return 2; }
        if (!strcmp(a, "--set") && nset < MAXV) {
            if (!parse_pair(v, &set_vr[nset], &set_val[nset])) return 2;
            ++nset;
        } else if (!strcmp(a, "--get") && nget < MAXV) {
            get_vr[nget++] = (fmi3ValueReference)strtoul(v, NULL, 10);
        } else if (!strcmp(a, "--t-end")) {
            t_end = strtod(v, NULL);
        } else if (!strcmp(a, "--dt")) {
            dt = strtod(v, NULL);
        } else if (!strcmp(a, "--runs")) {
            runs = atoi(v);
        } else if (!strcmp(a, "--trigger")) {
            if (!parse_pair(v, &trig_vr, &trig_val)) return 2;
            have_trigger = 1;
        } else if (!strcmp(a, "--expect")) {
            expect = v;
        } else {
            fprintf(stderr, "unknown option %s\n", a);
            return 2;
        }
        ++i;
    }

    char so[4096], res[4096];
    snprintf(so, sizeof so, "%s/binaries/x86_64-linux/%s.so", dir, mid);
    snprintf(res, sizeof res, "%s/resources/", dir);
    void* lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("DLOPEN_FAILED %s\n", dlerror());
        return 4;
    }
    fmi3InstantiateModelExchangeTYPE* instantiate = sym(lib, "fmi3InstantiateModelExchange");
    fmi3FreeInstanceTYPE* freeInstance = sym(lib, "fmi3FreeInstance");
    fmi3EnterInitializationModeTYPE* enterInit = sym(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE* exitInit = sym(lib, "fmi3ExitInitializationMode");
    fmi3EnterContinuousTimeModeTYPE* enterCT = sym(lib, "fmi3EnterContinuousTimeMode");
    fmi3GetNumberOfContinuousStatesTYPE* getNx = sym(lib, "fmi3GetNumberOfContinuousStates");
    fmi3GetContinuousStatesTYPE* getX = sym(lib, "fmi3GetContinuousStates");
    fmi3SetContinuousStatesTYPE* setX = sym(lib, "fmi3SetContinuousStates");
    fmi3GetContinuousStateDerivativesTYPE* getDx = sym(lib, "fmi3GetContinuousStateDerivatives");
    fmi3SetTimeTYPE* setTime = sym(lib, "fmi3SetTime");
    fmi3SetFloat64TYPE* setF = sym(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE* getF = sym(lib, "fmi3GetFloat64");
    fmi3TerminateTYPE* terminate = sym(lib, "fmi3Terminate");

    int failures = 0, null_instances = 0, trigger_error = 0;
#define CHECK(call, name)                                                     \
    do {                                                                      \
        fmi3Status s_ = (call);                                               \
        if (s_ != fmi3OK) {                                                   \
            printf("STATUS call=%s status=%d\n", name, (int)s_);              \
            ++failures;                                                       \
        }                                                                     \
    } while (0)

    for (int run = 0; run < runs; ++run) {
        char name[64];
        snprintf(name, sizeof name, "inst%d", run);
        fmi3Instance inst = instantiate(name, token, res, fmi3False, fmi3True, NULL, logger);
        printf("RUN %d %s\n", run, inst ? "instantiated" : "NULL");
        fflush(stdout);
        if (!inst) {
            ++null_instances;
            continue;
        }
        for (int k = 0; k < nset; ++k) CHECK(setF(inst, &set_vr[k], 1, &set_val[k], 1), "setFloat64");
        CHECK(enterInit(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0), "enterInitializationMode");
        CHECK(exitInit(inst), "exitInitializationMode");
        CHECK(enterCT(inst), "enterContinuousTimeMode");
        size_t nx = 0;
        CHECK(getNx(inst, &nx), "getNumberOfContinuousStates");
        if (nx > MAXV) nx = MAXV;
        double x[MAXV] = {0}, dx[MAXV] = {0}, t = 0.0;
        CHECK(getX(inst, x, nx), "getContinuousStates");
        long nsteps = (long)(t_end / dt + 0.5);
        for (long n = 0; n < nsteps && !failures; ++n) {
            CHECK(setTime(inst, t), "setTime");
            CHECK(setX(inst, x, nx), "setContinuousStates");
            CHECK(getDx(inst, dx, nx), "getContinuousStateDerivatives");
            for (size_t j = 0; j < nx; ++j) x[j] += dt * dx[j];
            t = (n + 1) * dt;
        }
        CHECK(setTime(inst, t), "setTime");
        CHECK(setX(inst, x, nx), "setContinuousStates");
        double out[MAXV];
        if (nget) CHECK(getF(inst, get_vr, nget, out, nget), "getFloat64");
        printf("RESULT run=%d t=%.17g", run, t);
        for (size_t j = 0; j < nx; ++j) printf(" x%zu=%.17g", j, x[j]);
        for (int k = 0; k < nget; ++k) printf(" vr%u=%.17g", get_vr[k], out[k]);
        printf("\n");
        if (have_trigger && run == 0) {
            fmi3Status s_set = setF(inst, &trig_vr, 1, &trig_val, 1);
            fmi3Status s_der = getDx(inst, dx, nx);
            fmi3Status s_get = nget ? getF(inst, get_vr, nget, out, nget) : fmi3OK;
            printf("TRIGGER run=%d set=%d der=%d get=%d\n", run, (int)s_set, (int)s_der, (int)s_get);
            trigger_error = s_set >= fmi3Error || s_der >= fmi3Error || s_get >= fmi3Error;
        } else {
            CHECK(terminate(inst), "terminate");
        }
        freeInstance(inst);
        printf("FREE run=%d\n", run);
        fflush(stdout);
    }

    int ok;
    if (!strcmp(expect, "instantiate-fail")) ok = null_instances == runs;
    else if (!strcmp(expect, "error")) ok = !failures && !null_instances && trigger_error;
    else ok = !failures && !null_instances;
    printf("DONE %s\n", ok ? "ok" : "failed");
    return ok ? 0 : 1;
}
