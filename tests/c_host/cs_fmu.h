/* One Co-Simulation FMU behind the same few calls for FMI 3.0 and FMI 2.0, loaded by dlopen
 * (Linux, macOS) or LoadLibrary (Windows): the hosts that drive several FMUs of either version
 * through identical code include this file.
 *
 * Every function returns 0 when the FMU answered OK (FMI 2.0 fmi2OK, FMI 3.0 fmi3OK). */
#ifndef TCPM_CS_FMU_H
#define TCPM_CS_FMU_H

#include <stdio.h>
#include <stdlib.h>

#ifdef _WIN32
#include <windows.h>
static void *cs_open_lib(const char *p) { return (void *)LoadLibraryA(p); }
static void *cs_lib_sym(void *l, const char *n) { return (void *)GetProcAddress((HMODULE)l, n); }
#else
#include <dlfcn.h>
static void *cs_open_lib(const char *p) { return dlopen(p, RTLD_NOW | RTLD_LOCAL); }
static void *cs_lib_sym(void *l, const char *n) { return dlsym(l, n); }
#endif

#include "fmi3Functions.h"
#include "fmi2Functions.h"

typedef struct {
    int version;                       /* 3 or 2 */
    void *inst;                        /* fmi3Instance or fmi2Component */
    fmi3InstantiateCoSimulationTYPE *i3;
    fmi3EnterInitializationModeTYPE *enter3;
    fmi3ExitInitializationModeTYPE *exit3;
    fmi3SetFloat64TYPE *set3;
    fmi3GetFloat64TYPE *get3;
    fmi3DoStepTYPE *step3;
    fmi3TerminateTYPE *term3;
    fmi3FreeInstanceTYPE *free3;
    fmi2InstantiateTYPE *i2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter2;
    fmi2ExitInitializationModeTYPE *exit2;
    fmi2SetRealTYPE *set2;
    fmi2GetRealTYPE *get2;
    fmi2DoStepTYPE *step2;
    fmi2TerminateTYPE *term2;
    fmi2FreeInstanceTYPE *free2;
    fmi2CallbackFunctions cb2;
} cs_fmu;

static void cs_logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e;
    printf("LOG %d %s %s\n", (int)s, c ? c : "", m ? m : "");
}

static void cs_logger2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                       fmi2String m, ...) {
    (void)e; (void)n;
    printf("LOG %d %s %s\n", (int)s, c ? c : "", m ? m : "");
}

/* Loads the FMI `version` library at `path`; 0, or 1 with a "FAIL ..." line printed. */
static int cs_load(cs_fmu *f, int version, const char *path) {
    void *l = cs_open_lib(path);
    f->version = version;
    f->inst = NULL;
    if (!l) {
        printf("FAIL cannot load %s\n", path);
        return 1;
    }
#define CS_SYM(field, name) \
    if (!(*(void **)&f->field = cs_lib_sym(l, name))) { \
        printf("FAIL missing symbol %s in %s\n", name, path); \
        return 1; \
    }
    if (version == 3) {
        CS_SYM(i3, "fmi3InstantiateCoSimulation")
        CS_SYM(enter3, "fmi3EnterInitializationMode")
        CS_SYM(exit3, "fmi3ExitInitializationMode")
        CS_SYM(set3, "fmi3SetFloat64")
        CS_SYM(get3, "fmi3GetFloat64")
        CS_SYM(step3, "fmi3DoStep")
        CS_SYM(term3, "fmi3Terminate")
        CS_SYM(free3, "fmi3FreeInstance")
    } else if (version == 2) {
        CS_SYM(i2, "fmi2Instantiate")
        CS_SYM(setup2, "fmi2SetupExperiment")
        CS_SYM(enter2, "fmi2EnterInitializationMode")
        CS_SYM(exit2, "fmi2ExitInitializationMode")
        CS_SYM(set2, "fmi2SetReal")
        CS_SYM(get2, "fmi2GetReal")
        CS_SYM(step2, "fmi2DoStep")
        CS_SYM(term2, "fmi2Terminate")
        CS_SYM(free2, "fmi2FreeInstance")
    } else {
        printf("FAIL FMI version %d (3 or 2)\n", version);
        return 1;
    }
#undef CS_SYM
    return 0;
}

/* Instantiates for Co-Simulation; `resources` may be NULL (FMI 3.0: the resource directory;
 * FMI 2.0: its file: URI). */
static int cs_instantiate(cs_fmu *f, const char *name, const char *token,
                          const char *resources) {
    if (f->version == 3) {
        f->inst = f->i3(name, token, resources, fmi3False, fmi3False, fmi3False, fmi3False,
                        NULL, 0, NULL, cs_logger3, NULL);
    } else {
        fmi2CallbackFunctions cb = {cs_logger2, calloc, free, NULL, NULL};
        f->cb2 = cb;
        f->inst = f->i2(name, fmi2CoSimulation, token, resources ? resources : "", &f->cb2,
                        fmi2False, fmi2False);
    }
    return f->inst == NULL;
}

/* Enters and leaves initialisation at time 0 (no tolerance, no stop time). */
static int cs_initialize(cs_fmu *f) {
    if (f->version == 3)
        return f->enter3(f->inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK
               || f->exit3(f->inst) != fmi3OK;
    return f->setup2(f->inst, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
           || f->enter2(f->inst) != fmi2OK || f->exit2(f->inst) != fmi2OK;
}

static int cs_set(cs_fmu *f, const unsigned *vr, size_t n, const double *v) {
    fmi3ValueReference r3[8];
    fmi2ValueReference r2[8];
    if (n > 8) return 1;
    for (size_t i = 0; i < n; i++) r3[i] = (fmi3ValueReference)vr[i], r2[i] = vr[i];
    if (f->version == 3) return f->set3(f->inst, r3, n, v, n) != fmi3OK;
    return f->set2(f->inst, r2, n, v) != fmi2OK;
}

static int cs_get(cs_fmu *f, const unsigned *vr, size_t n, double *v) {
    fmi3ValueReference r3[8];
    fmi2ValueReference r2[8];
    if (n > 8) return 1;
    for (size_t i = 0; i < n; i++) r3[i] = (fmi3ValueReference)vr[i], r2[i] = vr[i];
    if (f->version == 3) return f->get3(f->inst, r3, n, v, n) != fmi3OK;
    return f->get2(f->inst, r2, n, v) != fmi2OK;
}

/* One communication step from t of dt. */
static int cs_step(cs_fmu *f, double t, double dt) {
    if (f->version == 3) {
        fmi3Boolean ev, ts, er;
        double last;
        return f->step3(f->inst, t, dt, fmi3True, &ev, &ts, &er, &last) != fmi3OK;
    }
    return f->step2(f->inst, t, dt, fmi2True) != fmi2OK;
}

/* Terminates and frees the instance. */
static int cs_finish(cs_fmu *f) {
    int bad;
    if (f->version == 3) {
        bad = f->term3(f->inst) != fmi3OK;
        f->free3(f->inst);
    } else {
        bad = f->term2(f->inst) != fmi2OK;
        f->free2(f->inst);
    }
    f->inst = NULL;
    return bad;
}

#endif
