/* The Model Exchange side of one FMU for FMI 3.0 and FMI 2.0, on top of the loader of
 * benchmarks/cs_fmu.h (the library, set/get, initialisation, Co-Simulation, termination): the
 * test hosts that drive either interface of either version through identical code include
 * this file. Explicit Euler and the event iteration of the standard are all the integration
 * they need. */
#ifndef TCPM_ME_FMU_H
#define TCPM_ME_FMU_H

#include "../../benchmarks/cs_fmu.h"

/* the most continuous states me_euler_step takes */
#define ME_MAX_STATES 8

typedef struct {
    cs_fmu cs;                         /* the library, the common calls and Co-Simulation */
    fmi3InstantiateModelExchangeTYPE *i3;
    fmi3UpdateDiscreteStatesTYPE *update3;
    fmi3EnterContinuousTimeModeTYPE *ct3;
    fmi3SetTimeTYPE *time3;
    fmi3GetContinuousStatesTYPE *getx3;
    fmi3SetContinuousStatesTYPE *setx3;
    fmi3GetContinuousStateDerivativesTYPE *dx3;
    fmi3CompletedIntegratorStepTYPE *done3;
    fmi2NewDiscreteStatesTYPE *update2;
    fmi2EnterContinuousTimeModeTYPE *ct2;
    fmi2SetTimeTYPE *time2;
    fmi2GetContinuousStatesTYPE *getx2;
    fmi2SetContinuousStatesTYPE *setx2;
    fmi2GetDerivativesTYPE *dx2;
    fmi2CompletedIntegratorStepTYPE *done2;
} me_fmu;

/* Loads the FMI `version` library at `path` with its Co-Simulation and Model Exchange
 * functions; 0, or 1 with a "FAIL ..." line printed. */
static inline int me_load(me_fmu *m, int version, const char *path) {
    cs_fmu *f = &m->cs;
    if (cs_load(f, version, path)) return 1;
    int v3 = version == 3;
    /* the FMI 3.0 function `n3` into `f3`, or the FMI 2.0 `n2` into `f2` */
#define ME_SYM(f3, n3, f2, n2) \
    (v3 ? cs_sym(f, (void **)&m->f3, n3) : cs_sym(f, (void **)&m->f2, n2))
    return (v3 && cs_sym(f, (void **)&m->i3, "fmi3InstantiateModelExchange"))
           || ME_SYM(update3, "fmi3UpdateDiscreteStates", update2, "fmi2NewDiscreteStates")
           || ME_SYM(ct3, "fmi3EnterContinuousTimeMode", ct2, "fmi2EnterContinuousTimeMode")
           || ME_SYM(time3, "fmi3SetTime", time2, "fmi2SetTime")
           || ME_SYM(getx3, "fmi3GetContinuousStates", getx2, "fmi2GetContinuousStates")
           || ME_SYM(setx3, "fmi3SetContinuousStates", setx2, "fmi2SetContinuousStates")
           || ME_SYM(dx3, "fmi3GetContinuousStateDerivatives", dx2, "fmi2GetDerivatives")
           || ME_SYM(done3, "fmi3CompletedIntegratorStep", done2, "fmi2CompletedIntegratorStep");
#undef ME_SYM
}

/* Instantiates for Model Exchange; `resources` may be NULL (FMI 3.0: the resource directory;
 * FMI 2.0: its file: URI). */
static inline int me_instantiate(me_fmu *m, const char *name, const char *token,
                                 const char *resources) {
    cs_fmu *f = &m->cs;
    if (f->version == 2) return cs_instantiate2(f, fmi2ModelExchange, name, token, resources);
    f->inst = m->i3(name, token, resources, fmi3False, fmi3False, NULL, cs_logger3);
    return f->inst == NULL;
}

/* After initialisation: the event iteration of the standard (fmi3UpdateDiscreteStates or
 * fmi2NewDiscreteStates until no further update is needed), every output flag pre-filled with
 * the value that derails the host (a flag the FMU leaves unwritten then fails the run or never
 * ends the iteration, bounded at 100 calls), then Continuous-Time Mode. NULL, or what went
 * wrong. */
static inline const char *me_enter_continuous_time(me_fmu *m) {
    void *s = m->cs.inst;
    int need = 1;
    for (int calls = 0; need; calls++) {
        int wrong;
        if (calls == 100) return "the event iteration does not end";
        if (m->cs.version == 3) {
            fmi3Boolean up = fmi3True, term = fmi3True, nom = fmi3True, val = fmi3True,
                        next = fmi3True;
            double next_t = -1.0;
            if (m->update3(s, &up, &term, &nom, &val, &next, &next_t) != fmi3OK)
                return "fmi3UpdateDiscreteStates did not answer OK";
            need = up;
            wrong = term || nom || val || next;
        } else {
            fmi2EventInfo e;
            e.newDiscreteStatesNeeded = 2;   /* neither fmi2True nor fmi2False */
            e.terminateSimulation = fmi2True;
            e.nominalsOfContinuousStatesChanged = fmi2True;
            e.valuesOfContinuousStatesChanged = fmi2True;
            e.nextEventTimeDefined = fmi2True;
            e.nextEventTime = -1.0;
            if (m->update2(s, &e) != fmi2OK) return "fmi2NewDiscreteStates did not answer OK";
            need = e.newDiscreteStatesNeeded;
            wrong = need > 1 || e.terminateSimulation || e.nominalsOfContinuousStatesChanged
                    || e.valuesOfContinuousStatesChanged || e.nextEventTimeDefined;
        }
        if (wrong) return "the event iteration left a flag unwritten or wrong";
    }
    if (m->cs.version == 3 ? m->ct3(s) != fmi3OK : m->ct2(s) != fmi2OK)
        return "entering Continuous-Time Mode did not answer OK";
    return NULL;
}

/* One explicit Euler step of the `n` continuous states to `t_next` (from t_next - dt): the
 * derivatives at the current point, the time t_next, the new states, and
 * CompletedIntegratorStep (noSetFMUStatePriorToCurrentPoint true), whose enterEventMode and
 * terminateSimulation come back in *enter and *terminate (pre-filled true: an unwritten one
 * reads true). Returns CompletedIntegratorStep's status (0 OK, 1 Warning, 2 Discard, 3 Error,
 * 4 Fatal), or 3 when n exceeds ME_MAX_STATES or an earlier call did not answer OK. */
static inline int me_euler_step(me_fmu *m, size_t n, double t_next, double dt, int *enter,
                                int *terminate) {
    void *s = m->cs.inst;
    double x[ME_MAX_STATES], dx[ME_MAX_STATES];
    int v3 = m->cs.version == 3, st;
    if (n > ME_MAX_STATES) return 3;
    if (v3 ? m->getx3(s, x, n) != fmi3OK || m->dx3(s, dx, n) != fmi3OK
           : m->getx2(s, x, n) != fmi2OK || m->dx2(s, dx, n) != fmi2OK)
        return 3;
    for (size_t i = 0; i < n; i++) x[i] += dt * dx[i];
    if (v3 ? m->time3(s, t_next) != fmi3OK || m->setx3(s, x, n) != fmi3OK
           : m->time2(s, t_next) != fmi2OK || m->setx2(s, x, n) != fmi2OK)
        return 3;
    if (v3) {
        fmi3Boolean ev = fmi3True, ts = fmi3True;
        st = (int)m->done3(s, fmi3True, &ev, &ts);
        *enter = ev, *terminate = ts;
    } else {
        fmi2Boolean ev = fmi2True, ts = fmi2True;
        st = (int)m->done2(s, fmi2True, &ev, &ts);
        *enter = ev, *terminate = ts;
    }
    return st;
}

#endif
