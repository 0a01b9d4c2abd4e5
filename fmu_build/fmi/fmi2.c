/* tcp-muscle FMI layer: FMI 2.0 (Model Exchange and Co-Simulation), over either model core.
 *
 * The same state machine as the FMI 3.0 layer: every function checks its instance, its
 * arguments and that it is allowed in the present state, and returns a status with a log
 * message on every error. Value references are those of the FMI 3.0 variant. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#define MAGIC 0x54434d32u   /* "TCM2" */

/* a core without continuous states (the controller's) is Co-Simulation only */
#ifndef TCPM_HAS_ME
#define TCPM_HAS_ME 1
#endif
#ifndef TCPM_CS_ONLY_WHY   /* why Model Exchange is not provided (TCPM_HAS_ME 0) */
#define TCPM_CS_ONLY_WHY "a sampled controller has no continuous states"
#endif

typedef enum {
    Instantiated = 1 << 0,
    InitializationMode = 1 << 1,
    EventMode = 1 << 2,
    ContinuousTimeMode = 1 << 3,
    StepComplete = 1 << 4,
    Terminated = 1 << 5,
    StepFailed = 1 << 6,   /* Co-Simulation after fmi2DoStep returned fmi2Discard */
} State;

static const char *state_name(int s) {
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case EventMode: return "EventMode";
    case ContinuousTimeMode: return "ContinuousTimeMode";
    case StepComplete: return "StepComplete";
    case Terminated: return "Terminated";
    case StepFailed: return "StepFailed";
    default: return "unknown";
    }
}

/* the states of the FMI 2.0 state machine (Model Exchange: section 3.2.3 of the standard;
 * Co-Simulation: 4.2.4) */
#define ANY (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepComplete \
             | Terminated | StepFailed)

typedef struct {
    unsigned magic;
    int me;
    int state;
    int logging;
    char *name;
    fmi2ComponentEnvironment env;
    fmi2CallbackLogger log;
    tcpm_core c;
    tcpm_state_list states;      /* the FMU states this instance created */
    double stop_time;
    int stop_defined;
    char msg[TCPM_MSG];
} Inst;

static void logf_(Inst *s, fmi2Status st, const char *fmt, ...) {
    if (!s || !s->log) return;
    if (st == fmi2OK && !s->logging) return;
    char buf[TCPM_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    for (char *p = buf; *p; p++)   /* the FMI 2.0 logger takes a format string */
        if (*p == '%') *p = '?';
    const char *cat = st == fmi2Error || st == fmi2Fatal ? "logStatusError"
                    : st == fmi2Discard ? "logStatusDiscard"
                    : st == fmi2Warning ? "logStatusWarning" : "logEvents";
    s->log(s->env, s->name, st, cat, buf);
}

static fmi2Status fail(Inst *s, fmi2Status st) {
    logf_(s, st, "%s", s->msg);
    return st;
}

static int valid(fmi2Component c) { return c && ((Inst *)c)->magic == MAGIC; }

#define BEGIN(fn, mask)                                                                        \
    Inst *S = (Inst *)c;                                                                       \
    if (!valid(c)) return fmi2Error;                                                           \
    if (!(S->state & (mask))) {                                                                \
        logf_(S, fmi2Error, "%s: not allowed in state %s (%s)", fn, state_name(S->state),      \
              S->me ? "Model Exchange" : "Co-Simulation");                                     \
        return fmi2Error;                                                                      \
    }
#define NEED(cond, ...)                                                                        \
    if (!(cond)) {                                                                             \
        logf_(S, fmi2Error, __VA_ARGS__);                                                      \
        return fmi2Error;                                                                      \
    }
#define NOT_NULL(p, fn) NEED((p) != NULL, "%s: argument %s is NULL", fn, #p)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ANY);
    NEED(nCategories == 0 || categories, "fmi2SetDebugLogging: categories is NULL");
    for (size_t i = 0; i < nCategories; i++) {
        const char *k = categories[i];
        NEED(core_log_category(k), "fmi2SetDebugLogging: unknown log category '%s'",
             k ? k : "(NULL)");
    }
    S->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    fmi2CallbackLogger log = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *name = instanceName ? instanceName : "";
    if (!*name) {
        if (log) log(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: instanceName is "
                     "empty");
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (log) log(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: unknown fmuType");
        return NULL;
    }
    if (fmuType == fmi2ModelExchange && !TCPM_HAS_ME) {
        if (log) log(env, name, fmi2Error, "logStatusError", "fmi2Instantiate: the FMU provides "
                     "Co-Simulation only (" TCPM_CS_ONLY_WHY ")");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, TCPM_TOKEN) != 0) {
        if (log) {
            char buf[TCPM_MSG];
            snprintf(buf, sizeof buf, "fmi2Instantiate: fmuGUID '%s' does not match the FMU's "
                     "'%s' (a modelDescription.xml of another build?)",
                     fmuGUID ? fmuGUID : "(NULL)", TCPM_TOKEN);
            log(env, name, fmi2Error, "logStatusError", buf);
        }
        return NULL;
    }
    Inst *s = calloc(1, sizeof *s);
    if (!s || !(s->name = malloc(strlen(name) + 1))) {
        free(s);
        if (log) log(env, name, fmi2Fatal, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(s->name, name);
    s->magic = MAGIC;
    s->me = fmuType == fmi2ModelExchange;
    s->state = Instantiated;
    s->logging = loggingOn ? 1 : 0;
    s->env = env;
    s->log = log;
    core_init(&s->c);
    /* the core accepts the resource location as a file URI (FMI 2.0) or a path */
    if (core_open(&s->c, fmuResourceLocation, s->msg, sizeof s->msg)) {
        if (log) log(env, name, fmi2Fatal, "logStatusError", s->msg);
        free(s->name);
        free(s);
        return NULL;
    }
    if (s->msg[0] && log) log(env, name, fmi2Warning, "logStatusWarning", s->msg);
    return s;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!valid(c)) return;
    Inst *s = (Inst *)c;
    s->magic = 0;
    states_clear(&s->states);
    core_close(&s->c);
    free(s->name);
    free(s);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", Instantiated);
    const char *fn = "fmi2SetupExperiment";
    if (core_check_experiment(toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime,
                              fn, S->msg, sizeof S->msg))
        return fail(S, fmi2Error);
    S->c.time = startTime;
    S->stop_defined = stopTimeDefined ? 1 : 0;
    S->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", Instantiated);
    S->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", InitializationMode);
    if (core_exit_init(&S->c, "fmi2ExitInitializationMode", S->msg, sizeof S->msg))
        return fail(S, fmi2Error);
    S->state = S->me ? EventMode : StepComplete;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", S->me ? (EventMode | ContinuousTimeMode)
                                 : (StepComplete | StepFailed));
    S->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ANY);
    core_init(&S->c);
    S->state = Instantiated;
    return fmi2OK;
}

/* ------------------------------------------------------------------ getters and setters */

/* the getters: from Initialization Mode on (not in Instantiated) */
#define GET_MASK (ANY & ~Instantiated)
#define SET_MASK (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepComplete)
#define CHECK_ARRAYS(fn)                                                                       \
    NEED(nvr == 0 || vr, "%s: vr is NULL", fn);                                                \
    NEED(nvr == 0 || value, "%s: value is NULL", fn);

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    BEGIN("fmi2GetReal", GET_MASK);
    CHECK_ARRAYS("fmi2GetReal");
    for (size_t i = 0; i < nvr; i++)
        if (core_get_real(&S->c, vr[i], &value[i], "fmi2GetReal", S->msg, sizeof S->msg))
            return fail(S, fmi2Error);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN("fmi2SetReal", SET_MASK);
    CHECK_ARRAYS("fmi2SetReal");
    tcpm_set_rights r = {1, S->state & (Instantiated | InitializationMode),
                         S->state & (Instantiated | InitializationMode | EventMode
                                     | StepComplete)};
    for (size_t i = 0; i < nvr; i++)
        if (core_check_real(&S->c, vr[i], value[i], r, "fmi2SetReal", S->msg, sizeof S->msg))
            return fail(S, fmi2Error);
    for (size_t i = 0; i < nvr; i++) core_set_real(&S->c, vr[i], value[i]);
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN("fmi2GetInteger", GET_MASK);
    CHECK_ARRAYS("fmi2GetInteger");
    for (size_t i = 0; i < nvr; i++) {
        int v;
        if (core_get_int(&S->c, vr[i], V_I32, &v, "fmi2GetInteger", S->msg, sizeof S->msg))
            return fail(S, fmi2Error);
        value[i] = v;
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    BEGIN("fmi2GetBoolean", GET_MASK);
    CHECK_ARRAYS("fmi2GetBoolean");
    for (size_t i = 0; i < nvr; i++) {
        int v;
        if (core_get_int(&S->c, vr[i], V_BOOL, &v, "fmi2GetBoolean", S->msg, sizeof S->msg))
            return fail(S, fmi2Error);
        value[i] = v ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    BEGIN("fmi2GetString", GET_MASK);
    CHECK_ARRAYS("fmi2GetString");
    for (size_t i = 0; i < nvr; i++)
        if (core_get_string(&S->c, vr[i], &value[i], "fmi2GetString", S->msg, sizeof S->msg))
            return fail(S, fmi2Error);
    return fmi2OK;
}

/* Integer, Boolean, String: parameters only; check all, then apply all */
#define SET_OTHER(Name, CType, type, INT, STR)                                                 \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,      \
                             const CType value[]) {                                            \
        BEGIN("fmi2Set" #Name, SET_MASK);                                                      \
        CHECK_ARRAYS("fmi2Set" #Name);                                                         \
        tcpm_set_rights r = {1, S->state & (Instantiated | InitializationMode),                \
                             S->state & (Instantiated | InitializationMode | EventMode         \
                                         | StepComplete)};                                     \
        for (size_t i = 0; i < nvr; i++)                                                       \
            if (core_check_other(&S->c, vr[i], type, INT, STR, r, "fmi2Set" #Name, S->msg,     \
                                 sizeof S->msg))                                               \
                return fail(S, fmi2Error);                                                     \
        for (size_t i = 0; i < nvr; i++) core_set_other(&S->c, vr[i], INT, STR);               \
        return fmi2OK;                                                                         \
    }
SET_OTHER(Integer, fmi2Integer, V_I32, (int)value[i], NULL)
SET_OTHER(Boolean, fmi2Boolean, V_BOOL, value[i] ? 1 : 0, NULL)
SET_OTHER(String, fmi2String, V_STR, 0, value[i])

/* ------------------------------------------------------------------ FMU state */

/* the FMU-state calls of tcpm_core.h; W: the name of the state in their messages */
#define W "FMUstate"
#define STATES_FAIL(call) if (call) return fail(S, fmi2Error)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2GetFMUstate", ANY);
    NOT_NULL(FMUstate, "fmi2GetFMUstate");
    STATES_FAIL(states_capture(&S->states, FMUstate, S->me, S->state, &S->c, W,
                               "fmi2GetFMUstate", S->msg, sizeof S->msg));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN("fmi2SetFMUstate", ANY);
    STATES_FAIL(states_restore(&S->states, FMUstate, &S->c, &S->state, W, "fmi2SetFMUstate",
                               S->msg, sizeof S->msg));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", ANY);
    NOT_NULL(FMUstate, "fmi2FreeFMUstate");
    STATES_FAIL(states_release(&S->states, FMUstate, W, "fmi2FreeFMUstate", S->msg,
                               sizeof S->msg));
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ANY);
    NOT_NULL(size, "fmi2SerializedFMUstateSize");
    STATES_FAIL(states_own(&S->states, FMUstate, W, "fmi2SerializedFMUstateSize", S->msg,
                           sizeof S->msg) < 0);
    *size = core_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ANY);
    NOT_NULL(serialized, "fmi2SerializeFMUstate");
    STATES_FAIL(states_write(&S->states, FMUstate, (unsigned char *)serialized, size, W,
                             "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", S->msg,
                             sizeof S->msg));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    BEGIN("fmi2DeSerializeFMUstate", ANY);
    NOT_NULL(serialized, "fmi2DeSerializeFMUstate");
    NOT_NULL(FMUstate, "fmi2DeSerializeFMUstate");
    STATES_FAIL(states_read(&S->states, FMUstate, &S->c, (const unsigned char *)serialized,
                            size, S->me, ANY, W, "fmi2DeSerializeFMUstate", S->msg,
                            sizeof S->msg));
    return fmi2OK;
}
#undef W

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", InitializationMode | EventMode | ContinuousTimeMode
          | StepComplete | StepFailed | Terminated);
    const char *fn = "fmi2GetDirectionalDerivative";
    NEED(nUnknown == 0 || (vUnknown && dvUnknown), "%s: vUnknown_ref or dvUnknown is NULL", fn);
    NEED(nKnown == 0 || (vKnown && dvKnown), "%s: vKnown_ref or dvKnown is NULL", fn);
    for (size_t i = 0; i < nUnknown; i++) {
        double sum = 0.0;
        for (size_t j = 0; j < nKnown; j++) {
            double d;
            if (core_partial(&S->c, vUnknown[i], vKnown[j], &d, fn, S->msg, sizeof S->msg))
                return fail(S, fmi2Error);
            sum += d * dvKnown[j];
        }
        dvUnknown[i] = sum;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ Model Exchange */

#define ME(mask) (S->me ? (mask) : 0)
#define CS(mask) (S->me ? 0 : (mask))

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN("fmi2EnterEventMode", ME(ContinuousTimeMode));
    S->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    BEGIN("fmi2NewDiscreteStates", ME(EventMode));
    NOT_NULL(info, "fmi2NewDiscreteStates");
    /* the only events are the limits of the model's range, where the simulation ends */
    int end = core_limit_reached(&S->c, "fmi2NewDiscreteStates", S->msg, sizeof S->msg);
    info->newDiscreteStatesNeeded = fmi2False;   /* every field written on every call */
    info->terminateSimulation = end ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return end ? fail(S, fmi2Warning) : fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN("fmi2EnterContinuousTimeMode", ME(EventMode));
    S->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    BEGIN("fmi2CompletedIntegratorStep", ME(ContinuousTimeMode));
    (void)noSetFMUStatePriorToCurrentPoint;
    NOT_NULL(enterEventMode, "fmi2CompletedIntegratorStep");
    NOT_NULL(terminateSimulation, "fmi2CompletedIntegratorStep");
    /* a host that does not watch the event indicators still stops at the range limit */
    int end = core_limit_reached(&S->c, "fmi2CompletedIntegratorStep", S->msg, sizeof S->msg);
    *enterEventMode = fmi2False;
    *terminateSimulation = end ? fmi2True : fmi2False;
    return end ? fail(S, fmi2Warning) : fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN("fmi2SetTime", ME(EventMode | ContinuousTimeMode));
    NEED(isfinite(time), "fmi2SetTime: time = %g is not finite", time);
    S->c.time = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN("fmi2SetContinuousStates", ME(ContinuousTimeMode));
    NEED(nx == TCPM_NX, "fmi2SetContinuousStates: nx = %zu, the FMU has %d %s (%s)", nx,
         TCPM_NX, TCPM_NX > 1 ? "states" : "state", TCPM_STATE_NAMES);
    NOT_NULL(x, "fmi2SetContinuousStates");
    if (core_set_states(&S->c, x, "fmi2SetContinuousStates", S->msg, sizeof S->msg))
        return fail(S, fmi2Error);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN("fmi2GetDerivatives",
          ME(InitializationMode | EventMode | ContinuousTimeMode | Terminated));
    NEED(nx == TCPM_NX, "fmi2GetDerivatives: nx = %zu, the FMU has %d %s (%s)", nx, TCPM_NX,
         TCPM_NX > 1 ? "states" : "state", TCPM_STATE_NAMES);
    NOT_NULL(derivatives, "fmi2GetDerivatives");
    if (core_derivatives(&S->c, derivatives, "fmi2GetDerivatives", S->msg, sizeof S->msg))
        return fail(S, fmi2Error);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    BEGIN("fmi2GetEventIndicators",
          ME(InitializationMode | EventMode | ContinuousTimeMode | Terminated));
    NEED(ni == TCPM_NZ, "fmi2GetEventIndicators: ni = %zu, the FMU has %d event indicators", ni,
         TCPM_NZ);
    NOT_NULL(eventIndicators, "fmi2GetEventIndicators");
    core_event_indicators(&S->c, eventIndicators);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN("fmi2GetContinuousStates",
          ME(InitializationMode | EventMode | ContinuousTimeMode | Terminated));
    NEED(nx == TCPM_NX, "fmi2GetContinuousStates: nx = %zu, the FMU has %d %s (%s)", nx,
         TCPM_NX, TCPM_NX > 1 ? "states" : "state", TCPM_STATE_NAMES);
    NOT_NULL(x, "fmi2GetContinuousStates");
    core_get_states(&S->c, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    BEGIN("fmi2GetNominalsOfContinuousStates", ME(ANY));
    NEED(nx == TCPM_NX, "fmi2GetNominalsOfContinuousStates: nx = %zu, the FMU has %d %s (%s)",
         nx, TCPM_NX, TCPM_NX > 1 ? "states" : "state", TCPM_STATE_NAMES);
    NOT_NULL(x_nominal, "fmi2GetNominalsOfContinuousStates");
    for (int i = 0; i < TCPM_NX; i++) x_nominal[i] = TCPM_T_NOMINAL;
    return fmi2OK;
}

/* ------------------------------------------------------------------ Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives",
          CS(Instantiated | InitializationMode | StepComplete));
    (void)vr; (void)order; (void)value;
    NEED(nvr == 0, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false)");
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", CS(StepComplete | StepFailed | Terminated));
    (void)vr; (void)order; (void)value;
    NEED(nvr == 0, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    BEGIN("fmi2DoStep", CS(StepComplete));
    const char *fn = "fmi2DoStep";
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    double t = S->c.time, h = communicationStepSize;
    if (core_check_step(t, currentCommunicationPoint, h, S->stop_defined, S->stop_time, fn,
                        S->msg, sizeof S->msg))
        return fail(S, fmi2Error);
    int e = core_cs_step(&S->c, h, S->msg, sizeof S->msg);   /* rolled back on an error */
    if (e) {
        fmi2Status st = TCPM_CS_STATUS(e) ? fmi2Discard : fmi2Error;
        if (st == fmi2Discard) S->state = StepFailed;   /* until fmi2SetFMUstate or fmi2Reset */
        logf_(S, st, "step from t = %g s %s: %s", t, st == fmi2Discard ? "discarded" : "failed",
              S->msg);
        return st;
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", CS(StepComplete));
    logf_(S, fmi2Error, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", CS(StepComplete | StepFailed | Terminated));
    (void)s; (void)value;
    logf_(S, fmi2Discard, "fmi2GetStatus: no asynchronous step (fmi2DoStep never pends)");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", CS(StepComplete | StepFailed | Terminated));
    NOT_NULL(value, "fmi2GetRealStatus");
    NEED(s == fmi2LastSuccessfulTime, "fmi2GetRealStatus: status kind %d is not a Real status",
         (int)s);
    *value = S->c.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", CS(StepComplete | StepFailed | Terminated));
    (void)s; (void)value;
    logf_(S, fmi2Discard, "fmi2GetIntegerStatus: no Integer status");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", CS(StepComplete | StepFailed | Terminated));
    NOT_NULL(value, "fmi2GetBooleanStatus");
    NEED(s == fmi2Terminated, "fmi2GetBooleanStatus: status kind %d is not a Boolean status",
         (int)s);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN("fmi2GetStringStatus", CS(StepComplete | StepFailed | Terminated));
    (void)s; (void)value;
    logf_(S, fmi2Discard, "fmi2GetStringStatus: no String status");
    return fmi2Discard;
}
