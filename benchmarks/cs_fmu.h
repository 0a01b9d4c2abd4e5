/* One FMU behind the same few calls for FMI 3.0 and FMI 2.0, loaded by dlopen (Linux, macOS)
 * or LoadLibrary (Windows): the C hosts of the tests and the benchmarks' C drivers load their
 * FMUs through this file (Co-Simulation here, the Model Exchange calls on top of it in
 * tests/c_host/me_fmu.h). It ships with the benchmarks, whose drivers need it in an installed
 * package; the test hosts include it from there.
 *
 * Every int function returns 0 when the FMU answered OK (FMI 2.0 fmi2OK, FMI 3.0 fmi3OK). */
#ifndef TCPM_CS_FMU_H
#define TCPM_CS_FMU_H

#include <stdio.h>
#include <stdlib.h>

#ifdef _WIN32
#include <windows.h>
static inline void *cs_open_lib(const char *p) { return (void *)LoadLibraryA(p); }
static inline void *cs_lib_sym(void *l, const char *n) {
    return (void *)GetProcAddress((HMODULE)l, n);
}
#else
#include <dlfcn.h>
static inline void *cs_open_lib(const char *p) { return dlopen(p, RTLD_NOW | RTLD_LOCAL); }
static inline void *cs_lib_sym(void *l, const char *n) { return dlsym(l, n); }
#endif

#include "fmi3Functions.h"
#include "fmi2Functions.h"

typedef struct {
    int version;                       /* 3 or 2 */
    void *lib;                         /* the loaded library */
    const char *path;                  /* its path (for messages) */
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

/* how many log messages the FMUs of this process have sent */
static int cs_n_logs = 0;

static inline void cs_logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c,
                              fmi3String m) {
    (void)e;
    cs_n_logs++;
    printf("LOG %d %s %s\n", (int)s, c ? c : "", m ? m : "");
}

static inline void cs_logger2(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s,
                              fmi2String c, fmi2String m, ...) {
    (void)e; (void)n;
    cs_n_logs++;
    printf("LOG %d %s %s\n", (int)s, c ? c : "", m ? m : "");
}

/* The function `name` of the loaded library into `*slot`; 0, or 1 with a "FAIL ..." line. */
static inline int cs_sym(const cs_fmu *f, void **slot, const char *name) {
    if ((*slot = cs_lib_sym(f->lib, name))) return 0;
    printf("FAIL missing symbol %s in %s\n", name, f->path);
    return 1;
}

/* `field` of `f` (a function pointer) from the library's function `name` */
#define CS_SYM(f, field, name) cs_sym((f), (void **)&(f)->field, (name))

/* Loads the FMI `version` library at `path`; 0, or 1 with a "FAIL ..." line printed. */
static inline int cs_load(cs_fmu *f, int version, const char *path) {
    f->version = version;
    f->path = path;
    f->inst = NULL;
    if (!(f->lib = cs_open_lib(path))) {
        printf("FAIL cannot load %s\n", path);
        return 1;
    }
    if (version == 3)
        return CS_SYM(f, i3, "fmi3InstantiateCoSimulation")
               || CS_SYM(f, enter3, "fmi3EnterInitializationMode")
               || CS_SYM(f, exit3, "fmi3ExitInitializationMode")
               || CS_SYM(f, set3, "fmi3SetFloat64") || CS_SYM(f, get3, "fmi3GetFloat64")
               || CS_SYM(f, step3, "fmi3DoStep") || CS_SYM(f, term3, "fmi3Terminate")
               || CS_SYM(f, free3, "fmi3FreeInstance");
    if (version == 2)
        return CS_SYM(f, i2, "fmi2Instantiate") || CS_SYM(f, setup2, "fmi2SetupExperiment")
               || CS_SYM(f, enter2, "fmi2EnterInitializationMode")
               || CS_SYM(f, exit2, "fmi2ExitInitializationMode")
               || CS_SYM(f, set2, "fmi2SetReal") || CS_SYM(f, get2, "fmi2GetReal")
               || CS_SYM(f, step2, "fmi2DoStep") || CS_SYM(f, term2, "fmi2Terminate")
               || CS_SYM(f, free2, "fmi2FreeInstance");
    printf("FAIL FMI version %d (3 or 2)\n", version);
    return 1;
}

/* FMI 2.0: instantiates as `type` (the callbacks kept in `f`); 0 when not NULL. */
static inline int cs_instantiate2(cs_fmu *f, fmi2Type type, const char *name,
                                  const char *token, const char *resources) {
    fmi2CallbackFunctions cb = {cs_logger2, calloc, free, NULL, NULL};
    f->cb2 = cb;
    f->inst = f->i2(name, type, token, resources ? resources : "", &f->cb2, fmi2False,
                    fmi2False);
    return f->inst == NULL;
}

/* Instantiates for Co-Simulation; `resources` may be NULL (FMI 3.0: the resource directory;
 * FMI 2.0: its file: URI). */
static inline int cs_instantiate(cs_fmu *f, const char *name, const char *token,
                                 const char *resources) {
    if (f->version == 2) return cs_instantiate2(f, fmi2CoSimulation, name, token, resources);
    f->inst = f->i3(name, token, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL,
                    0, NULL, cs_logger3, NULL);
    return f->inst == NULL;
}

/* Enters and leaves initialisation at time 0, no tolerance, with the stop time `stop` when
 * `stop_defined`. */
static inline int cs_initialize_until(cs_fmu *f, int stop_defined, double stop) {
    if (f->version == 3)
        return f->enter3(f->inst, fmi3False, 0.0, 0.0, stop_defined ? fmi3True : fmi3False,
                         stop) != fmi3OK
               || f->exit3(f->inst) != fmi3OK;
    return f->setup2(f->inst, fmi2False, 0.0, 0.0, stop_defined ? fmi2True : fmi2False,
                     stop) != fmi2OK
           || f->enter2(f->inst) != fmi2OK || f->exit2(f->inst) != fmi2OK;
}

/* Enters and leaves initialisation at time 0 (no tolerance, no stop time). */
static inline int cs_initialize(cs_fmu *f) { return cs_initialize_until(f, 0, 0.0); }

/* the hosts' value references (unsigned) are fmi3ValueReference (uint32_t) and
 * fmi2ValueReference (unsigned int) on every platform the hosts are built for */
typedef char cs_vr_is_unsigned[sizeof(unsigned) == sizeof(fmi3ValueReference)
                               && sizeof(unsigned) == sizeof(fmi2ValueReference) ? 1 : -1];

static inline int cs_set(cs_fmu *f, const unsigned *vr, size_t n, const double *v) {
    if (f->version == 3)
        return f->set3(f->inst, (const fmi3ValueReference *)vr, n, v, n) != fmi3OK;
    return f->set2(f->inst, vr, n, v) != fmi2OK;
}

static inline int cs_get(cs_fmu *f, const unsigned *vr, size_t n, double *v) {
    if (f->version == 3)
        return f->get3(f->inst, (const fmi3ValueReference *)vr, n, v, n) != fmi3OK;
    return f->get2(f->inst, vr, n, v) != fmi2OK;
}

/* One communication step from t of dt. */
static inline int cs_step(cs_fmu *f, double t, double dt) {
    if (f->version == 3) {
        fmi3Boolean ev, ts, er;
        double last;
        return f->step3(f->inst, t, dt, fmi3True, &ev, &ts, &er, &last) != fmi3OK;
    }
    return f->step2(f->inst, t, dt, fmi2True) != fmi2OK;
}

/* Terminates and frees the instance. */
static inline int cs_finish(cs_fmu *f) {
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
