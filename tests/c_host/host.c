/*
 * Minimal FMI 3.0 host (a non-Python process) for the tcp-muscle FMU on either
 * model core.  Build: cc -I<directory of fmi3Functions.h> host.c -ldl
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
 *   --mode M          euler (default): the explicit-Euler loop above;
 *                     events: the FMI 3.0 Model Exchange event loop (section 3.2):
 *                       initialisation, Event Mode with fmi3UpdateDiscreteStates
 *                       until no update is needed, Continuous-Time Mode with
 *                       explicit Euler, event indicators, time events and
 *                       fmi3CompletedIntegratorStep;
 *                     cs: Co-Simulation with fmi3DoStep of size --dt
 *   --prefill P       wrong (default): every output flag is set to the value
 *                     that derails the host before each call (needs update,
 *                     terminate, nominals/values changed, next event at the
 *                     current time, enter event mode, early return); an
 *                     unwritten flag then ends the run early, fires events or
 *                     never leaves the event iteration;
 *                     sentinel: every flag byte is filled with 0x5A; any flag
 *                     still 0x5A after a successful call is reported unwritten
 *   --max-iterations N bound of fmi3UpdateDiscreteStates calls in one Event
 *                     Mode and of event-mode entries (default 100): the loop
 *                     is bounded by a count, never by wall-clock time
 *
 * Output (one record a line): LOG status=S msg=...,  RUN n instantiated|NULL,
 * RESULT run=n t=T x0=X vr<k>=V ...,  TRIGGER run=n set=S der=S get=S,
 * STATUS call=NAME status=S (non-OK statuses only),  EVENTS run=n updates=U
 * entries=E terminated=0|1 (modes events/cs),  UNWRITTEN call=NAME flag=F,
 * LOOP_BOUND call=NAME,  DONE ok|failed.
 * Exit status 0 when the expectation holds.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define MAXV 32
#define SENTINEL 0x5A

static int prefill_sentinel = 0; /* --prefill sentinel */
static int unwritten = 0;        /* flags found unwritten */

/* Pre-fill an output flag: the derailing value, or the sentinel byte. */
static void fill_flag(fmi3Boolean* b)
{
    if (prefill_sentinel) memset(b, SENTINEL, sizeof *b);
    else *b = fmi3True;
}

static void fill_real(fmi3Float64* x, double wrong)
{
    if (prefill_sentinel) memset(x, SENTINEL, sizeof *x);
    else *x = wrong;
}

/* A flag the FMU must have written: 0 or 1, never the sentinel byte. */
static int flag_value(const char* call, const char* name, const fmi3Boolean* b)
{
    unsigned char v;
    memcpy(&v, b, 1);
    if (v > 1) {
        printf("UNWRITTEN call=%s flag=%s byte=%d\n", call, name, (int)v);
        ++unwritten;
        return 0;
    }
    return v;
}

static int real_written(const char* call, const char* name, const fmi3Float64* x)
{
    unsigned char pattern[sizeof *x];
    memset(pattern, SENTINEL, sizeof pattern);
    if (prefill_sentinel && !memcmp(pattern, x, sizeof *x)) {
        printf("UNWRITTEN call=%s flag=%s\n", call, name);
        ++unwritten;
        return 0;
    }
    return 1;
}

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
    int nset = 0, nget = 0, runs = 2, have_trigger = 0, max_iter = 100;
    const char* mode = "euler";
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
        } else if (!strcmp(a, "--mode")) {
            mode = v;
            if (strcmp(v, "euler") && strcmp(v, "events") && strcmp(v, "cs")) return 2;
        } else if (!strcmp(a, "--prefill")) {
            if (strcmp(v, "wrong") && strcmp(v, "sentinel")) return 2;
            prefill_sentinel = !strcmp(v, "sentinel");
        } else if (!strcmp(a, "--max-iterations")) {
            max_iter = atoi(v);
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
    const int cs = !strcmp(mode, "cs"), events = !strcmp(mode, "events");
    /* common functions; the interface-specific ones only for the mode run */
    fmi3FreeInstanceTYPE* freeInstance = sym(lib, "fmi3FreeInstance");
    fmi3EnterInitializationModeTYPE* enterInit = sym(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE* exitInit = sym(lib, "fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE* setF = sym(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE* getF = sym(lib, "fmi3GetFloat64");
    fmi3TerminateTYPE* terminate = sym(lib, "fmi3Terminate");
    fmi3InstantiateModelExchangeTYPE* instantiate = NULL;
    fmi3InstantiateCoSimulationTYPE* instantiateCS = NULL;
    fmi3EnterContinuousTimeModeTYPE* enterCT = NULL;
    fmi3GetNumberOfContinuousStatesTYPE* getNx = NULL;
    fmi3GetNumberOfEventIndicatorsTYPE* getNz = NULL;
    fmi3GetContinuousStatesTYPE* getX = NULL;
    fmi3SetContinuousStatesTYPE* setX = NULL;
    fmi3GetContinuousStateDerivativesTYPE* getDx = NULL;
    fmi3GetEventIndicatorsTYPE* getZ = NULL;
    fmi3SetTimeTYPE* setTime = NULL;
    fmi3EnterEventModeTYPE* enterEvent = NULL;
    fmi3UpdateDiscreteStatesTYPE* update = NULL;
    fmi3CompletedIntegratorStepTYPE* completed = NULL;
    fmi3DoStepTYPE* doStep = NULL;
    if (cs) {
        instantiateCS = sym(lib, "fmi3InstantiateCoSimulation");
        doStep = sym(lib, "fmi3DoStep");
    } else {
        instantiate = sym(lib, "fmi3InstantiateModelExchange");
        enterCT = sym(lib, "fmi3EnterContinuousTimeMode");
        getNx = sym(lib, "fmi3GetNumberOfContinuousStates");
        getX = sym(lib, "fmi3GetContinuousStates");
        setX = sym(lib, "fmi3SetContinuousStates");
        getDx = sym(lib, "fmi3GetContinuousStateDerivatives");
        setTime = sym(lib, "fmi3SetTime");
    }
    if (events) {
        getNz = sym(lib, "fmi3GetNumberOfEventIndicators");
        getZ = sym(lib, "fmi3GetEventIndicators");
        enterEvent = sym(lib, "fmi3EnterEventMode");
        update = sym(lib, "fmi3UpdateDiscreteStates");
        completed = sym(lib, "fmi3CompletedIntegratorStep");
    }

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
        fmi3Instance inst = cs
            ? instantiateCS(name, token, res, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0,
                            NULL, logger, NULL)
            : instantiate(name, token, res, fmi3False, fmi3True, NULL, logger);
        printf("RUN %d %s\n", run, inst ? "instantiated" : "NULL");
        fflush(stdout);
        if (!inst) {
            ++null_instances;
            continue;
        }
        for (int k = 0; k < nset; ++k) CHECK(setF(inst, &set_vr[k], 1, &set_val[k], 1), "setFloat64");
        if (events || cs) CHECK(enterInit(inst, fmi3True, 1e-6, 0.0, fmi3True, t_end), "enterInitializationMode");
        else CHECK(enterInit(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0), "enterInitializationMode");
        CHECK(exitInit(inst), "exitInitializationMode");
        size_t nx = 0, nz = 0;
        double x[MAXV] = {0}, dx[MAXV] = {0}, z[MAXV] = {0}, z_prev[MAXV] = {0}, t = 0.0;
        long updates = 0, entries = 0;
        int terminated = 0, bounded = 0;
        fmi3Boolean need, term, nominals_changed, values_changed, next_defined, enter_event, early;
        fmi3Float64 next_time = 0.0, last = 0.0;

/* Event Mode: fmi3UpdateDiscreteStates until no update is needed (bounded). */
#define EVENT_ITERATION()                                                                 \
        do {                                                                              \
            int done_ = 0;                                                                \
            for (int k_ = 0; !done_ && !failures; ++k_) {                                 \
                if (k_ >= max_iter) {                                                     \
                    printf("LOOP_BOUND call=fmi3UpdateDiscreteStates\n");               \
                    bounded = 1; ++failures;                                              \
                    break;                                                                \
                }                                                                         \
                fill_flag(&need); fill_flag(&term); fill_flag(&nominals_changed);         \
                fill_flag(&values_changed); fill_flag(&next_defined);                     \
                fill_real(&next_time, t);                                                 \
                CHECK(update(inst, &need, &term, &nominals_changed, &values_changed,      \
                             &next_defined, &next_time), "updateDiscreteStates");         \
                ++updates;                                                                \
                const char* u_ = "fmi3UpdateDiscreteStates";                              \
                int need_ = flag_value(u_, "discreteStatesNeedUpdate", &need);            \
                terminated |= flag_value(u_, "terminateSimulation", &term);               \
                flag_value(u_, "nominalsOfContinuousStatesChanged", &nominals_changed);   \
                if (flag_value(u_, "valuesOfContinuousStatesChanged", &values_changed)    \
                    && nx) CHECK(getX(inst, x, nx), "getContinuousStates");               \
                if (flag_value(u_, "nextEventTimeDefined", &next_defined))                \
                    real_written(u_, "nextEventTime", &next_time);                        \
                else next_time = INFINITY;                                                \
                done_ = terminated || !need_ || unwritten;                                \
            }                                                                             \
        } while (0)

        if (events) {
            CHECK(getNx(inst, &nx), "getNumberOfContinuousStates");
            CHECK(getNz(inst, &nz), "getNumberOfEventIndicators");
            if (nx > MAXV) nx = MAXV;
            if (nz > MAXV) nz = MAXV;
            EVENT_ITERATION();
            if (!terminated && !failures) {
                CHECK(enterCT(inst), "enterContinuousTimeMode");
                CHECK(getX(inst, x, nx), "getContinuousStates");
                if (nz) CHECK(getZ(inst, z_prev, nz), "getEventIndicators");
            }
            long nsteps = (long)(t_end / dt + 0.5);
            for (long n = 0; n < nsteps && !terminated && !failures && !unwritten; ++n) {
                double t_next = (n + 1) * dt;
                int time_event = next_defined && next_time <= t_next;
                if (time_event) t_next = next_time > t ? next_time : t;
                CHECK(getDx(inst, dx, nx), "getContinuousStateDerivatives");
                for (size_t j = 0; j < nx; ++j) x[j] += (t_next - t) * dx[j];
                t = t_next;
                CHECK(setTime(inst, t), "setTime");
                CHECK(setX(inst, x, nx), "setContinuousStates");
                int state_event = 0;
                if (nz) {
                    CHECK(getZ(inst, z, nz), "getEventIndicators");
                    for (size_t j = 0; j < nz; ++j) {
                        state_event |= (z_prev[j] <= 0) != (z[j] <= 0);
                        z_prev[j] = z[j];
                    }
                }
                fill_flag(&enter_event); fill_flag(&term);
                CHECK(completed(inst, fmi3True, &enter_event, &term), "completedIntegratorStep");
                int enter_ = flag_value("fmi3CompletedIntegratorStep", "enterEventMode", &enter_event);
                terminated |= flag_value("fmi3CompletedIntegratorStep", "terminateSimulation", &term);
                if (terminated || failures || unwritten) break;
                if (enter_ || state_event || time_event) {
                    if (++entries > max_iter) {
                        printf("LOOP_BOUND call=fmi3EnterEventMode\n");
                        bounded = 1; ++failures;
                        break;
                    }
                    CHECK(enterEvent(inst), "enterEventMode");
                    EVENT_ITERATION();
                    if (terminated || failures) break;
                    CHECK(enterCT(inst), "enterContinuousTimeMode");
                    if (nz) CHECK(getZ(inst, z_prev, nz), "getEventIndicators");
                }
                if (time_event && t < (n + 1) * dt) --n; /* finish the interrupted step */
            }
        } else if (cs) {
            long nsteps = (long)(t_end / dt + 0.5);
            for (long n = 0; n < nsteps && !terminated && !failures && !unwritten; ++n) {
                double h = (n + 1) * dt - t;
                fill_flag(&need); fill_flag(&term); fill_flag(&early);
                fill_real(&last, NAN);
                CHECK(doStep(inst, t, h, fmi3True, &need, &term, &early, &last), "doStep");
                const char* d_ = "fmi3DoStep";
                entries += flag_value(d_, "eventHandlingNeeded", &need);
                terminated |= flag_value(d_, "terminateSimulation", &term);
                int early_ = flag_value(d_, "earlyReturn", &early);
                if (!real_written(d_, "lastSuccessfulTime", &last)) break;
                if (last != last) { printf("UNWRITTEN call=fmi3DoStep flag=lastSuccessfulTime\n"); ++unwritten; break; }
                t = early_ ? last : t + h;
            }
        } else {
            CHECK(enterCT(inst), "enterContinuousTimeMode");
            CHECK(getNx(inst, &nx), "getNumberOfContinuousStates");
            if (nx > MAXV) nx = MAXV;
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
        }
        if (events || cs) {
            printf("EVENTS run=%d updates=%ld entries=%ld terminated=%d bounded=%d\n", run, updates,
                   entries, terminated, bounded);
        }
        double out[MAXV];
        if (nget) CHECK(getF(inst, get_vr, nget, out, nget), "getFloat64");
        printf("RESULT run=%d t=%.17g", run, t);
        for (size_t j = 0; j < nx; ++j) printf(" x%zu=%.17g", j, x[j]);
        for (int k = 0; k < nget; ++k) printf(" vr%u=%.17g", get_vr[k], out[k]);
        printf("\n");
        if (have_trigger && run == 0 && !cs) {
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
    failures += unwritten;
    if (!strcmp(expect, "instantiate-fail")) ok = null_instances == runs;
    else if (!strcmp(expect, "error")) ok = !failures && !null_instances && trigger_error;
    else ok = !failures && !null_instances;
    printf("DONE %s\n", ok ? "ok" : "failed");
    return ok ? 0 : 1;
}
