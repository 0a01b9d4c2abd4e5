/* tcp-muscle FMI layer: FMI 3.0 (Model Exchange and Co-Simulation), over either model core.
 *
 * One state machine: every function checks its instance, its arguments and that it is allowed
 * in the present state, and returns a status with a log message on every error. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#define MAGIC 0x54434d33u   /* "TCM3" */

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
    StepMode = 1 << 4,
    Terminated = 1 << 5,
} State;

static const char *state_name(int s) {
    switch (s) {
    case Instantiated: return "Instantiated";
    case InitializationMode: return "InitializationMode";
    case EventMode: return "EventMode";
    case ContinuousTimeMode: return "ContinuousTimeMode";
    case StepMode: return "StepMode";
    case Terminated: return "Terminated";
    default: return "unknown";
    }
}

#define ANY (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode \
             | Terminated)

typedef struct {
    unsigned magic;
    int me;                      /* 1 Model Exchange, 0 Co-Simulation */
    int state;
    int logging;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    tcpm_core c;
    tcpm_state_list states;      /* the FMU states this instance created */
    int stop_defined;
    double stop_time;
    char msg[TCPM_MSG];
} Inst;

static void logf_(Inst *s, fmi3Status st, const char *fmt, ...) {
    if (!s || !s->log) return;
    if (st == fmi3OK && !s->logging) return;
    char buf[TCPM_MSG];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    const char *cat = st == fmi3Error || st == fmi3Fatal ? "logStatusError"
                    : st == fmi3Discard ? "logStatusDiscard"
                    : st == fmi3Warning ? "logStatusWarning" : "logEvents";
    s->log(s->env, st, cat, buf);
}

static fmi3Status fail(Inst *s, fmi3Status st) {
    logf_(s, st, "%s", s->msg);
    return st;
}

static int valid(fmi3Instance instance) {
    return instance && ((Inst *)instance)->magic == MAGIC;
}

/* instance and state check of every function */
#define BEGIN(fn, mask)                                                                        \
    Inst *S = (Inst *)instance;                                                                \
    if (!valid(instance)) return fmi3Error;                                                    \
    if (!(S->state & (mask))) {                                                                \
        logf_(S, fmi3Error, "%s: not allowed in state %s", fn, state_name(S->state));          \
        return fmi3Error;                                                                      \
    }
#define NEED(cond, fn, ...)                                                                    \
    if (!(cond)) {                                                                             \
        logf_(S, fmi3Error, __VA_ARGS__);                                                      \
        return fmi3Error;                                                                      \
    }
#define NOT_NULL(p, fn) NEED((p) != NULL, fn, "%s: argument %s is NULL", fn, #p)

/* ------------------------------------------------------------------ inquire, logging */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", ANY);
    NEED(nCategories == 0 || categories, fn, "fmi3SetDebugLogging: categories is NULL");
    for (size_t i = 0; i < nCategories; i++) {
        const char *c = categories[i];
        NEED(core_log_category(c), fn, "fmi3SetDebugLogging: unknown log category '%s'",
             c ? c : "(NULL)");
    }
    S->logging = loggingOn ? 1 : 0;
    return fmi3OK;
}

/* ------------------------------------------------------------------ instantiation */

static fmi3Instance instantiate(int me, fmi3String name, fmi3String token,
                                fmi3String resources, fmi3Boolean visible,
                                fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                fmi3LogMessageCallback log) {
    (void)visible;
    const char *fn = me ? "fmi3InstantiateModelExchange" : "fmi3InstantiateCoSimulation";
    if (me && !TCPM_HAS_ME) {
        if (log) log(env, fmi3Error, "logStatusError", "fmi3InstantiateModelExchange: the FMU "
                     "provides Co-Simulation only (" TCPM_CS_ONLY_WHY ")");
        return NULL;
    }
    if (!name || !*name) {
        if (log) log(env, fmi3Error, "logStatusError", "instantiation: instanceName is empty");
        return NULL;
    }
    if (!token || strcmp(token, TCPM_TOKEN) != 0) {
        if (log) {
            char buf[TCPM_MSG];
            snprintf(buf, sizeof buf, "%s: instantiationToken '%s' does not match the FMU's "
                     "'%s' (a modelDescription.xml of another build?)", fn,
                     token ? token : "(NULL)", TCPM_TOKEN);
            log(env, fmi3Error, "logStatusError", buf);
        }
        return NULL;
    }
    Inst *s = calloc(1, sizeof *s);
    if (!s || !(s->name = malloc(strlen(name) + 1))) {
        free(s);
        if (log) log(env, fmi3Fatal, "logStatusError", "instantiation: out of memory");
        return NULL;
    }
    strcpy(s->name, name);
    s->magic = MAGIC;
    s->me = me;
    s->state = Instantiated;
    s->logging = loggingOn ? 1 : 0;
    s->env = env;
    s->log = log;
    core_init(&s->c);
    if (core_open(&s->c, resources, s->msg, sizeof s->msg)) {
        if (log) log(env, fmi3Fatal, "logStatusError", s->msg);
        free(s->name);
        free(s);
        return NULL;
    }
    if (s->msg[0] && log) log(env, fmi3Warning, "logStatusWarning", s->msg);
    return s;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return instantiate(1, instanceName, instantiationToken, resourcePath, visible, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: eventModeUsed = true, but the FMU has no "
                       "event mode in Co-Simulation (hasEventMode = false)");
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: the FMU provides no intermediate update "
                       "(nRequiredIntermediateVariables must be 0)");
        return NULL;
    }
    return instantiate(0, instanceName, instantiationToken, resourcePath, visible, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: the FMU supports Model Exchange and "
                   "Co-Simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!valid(instance)) return;
    Inst *s = (Inst *)instance;
    s->magic = 0;
    states_clear(&s->states);
    core_close(&s->c);
    free(s->name);
    free(s);
}

/* ------------------------------------------------------------------ modes */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN("fmi3EnterInitializationMode", Instantiated);
    const char *fn = "fmi3EnterInitializationMode";
    if (core_check_experiment(toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime,
                              fn, S->msg, sizeof S->msg))
        return fail(S, fmi3Error);
    S->c.time = startTime;
    S->stop_defined = stopTimeDefined ? 1 : 0;
    S->stop_time = stopTime;
    S->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN("fmi3ExitInitializationMode", InitializationMode);
    if (core_exit_init(&S->c, "fmi3ExitInitializationMode", S->msg, sizeof S->msg))
        return fail(S, fmi3Error);
    S->state = S->me ? EventMode : StepMode;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    BEGIN("fmi3EnterEventMode", S->me ? ContinuousTimeMode : 0);
    S->state = EventMode;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN("fmi3Terminate", EventMode | ContinuousTimeMode | StepMode);
    S->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN("fmi3Reset", ANY);
    core_init(&S->c);
    S->state = Instantiated;
    return fmi3OK;
}

/* ------------------------------------------------------------------ getters and setters */

#define GET_MASK (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode \
                  | Terminated)
#define SET_MASK (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | StepMode)

#define CHECK_ARRAYS(fn)                                                                       \
    NEED(nValueReferences == 0 || valueReferences, fn, "%s: valueReferences is NULL", fn);     \
    NEED(nValueReferences == 0 || values, fn, "%s: values is NULL", fn);                       \
    NEED(nValues == nValueReferences, fn,                                                      \
         "%s: nValues = %zu does not match nValueReferences = %zu (the FMU has no arrays)",    \
         fn, nValues, nValueReferences);

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    BEGIN("fmi3GetFloat64", GET_MASK);
    const char *fn = "fmi3GetFloat64";
    CHECK_ARRAYS(fn);
    for (size_t i = 0; i < nValueReferences; i++) {
        int e = core_get_real(&S->c, valueReferences[i], &values[i], fn, S->msg, sizeof S->msg);
        if (e) return fail(S, fmi3Error);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    BEGIN("fmi3SetFloat64", SET_MASK);
    const char *fn = "fmi3SetFloat64";
    CHECK_ARRAYS(fn);
    tcpm_set_rights r = {1, S->state & (Instantiated | InitializationMode),
                         S->state & (Instantiated | InitializationMode | EventMode | StepMode)};
    for (size_t i = 0; i < nValueReferences; i++)   /* check all, then apply all */
        if (core_check_real(&S->c, valueReferences[i], values[i], r, fn, S->msg, sizeof S->msg))
            return fail(S, fmi3Error);
    for (size_t i = 0; i < nValueReferences; i++)
        core_set_real(&S->c, valueReferences[i], values[i]);
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    BEGIN("fmi3GetInt32", GET_MASK);
    const char *fn = "fmi3GetInt32";
    CHECK_ARRAYS(fn);
    for (size_t i = 0; i < nValueReferences; i++) {
        int v;
        if (core_get_int(&S->c, valueReferences[i], V_I32, &v, fn, S->msg, sizeof S->msg))
            return fail(S, fmi3Error);
        values[i] = v;
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    BEGIN("fmi3GetBoolean", GET_MASK);
    const char *fn = "fmi3GetBoolean";
    CHECK_ARRAYS(fn);
    for (size_t i = 0; i < nValueReferences; i++) {
        int v;
        if (core_get_int(&S->c, valueReferences[i], V_BOOL, &v, fn, S->msg, sizeof S->msg))
            return fail(S, fmi3Error);
        values[i] = v ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    BEGIN("fmi3GetString", GET_MASK);
    const char *fn = "fmi3GetString";
    CHECK_ARRAYS(fn);
    for (size_t i = 0; i < nValueReferences; i++)
        if (core_get_string(&S->c, valueReferences[i], &values[i], fn, S->msg, sizeof S->msg))
            return fail(S, fmi3Error);
    return fmi3OK;
}

/* Int32, Boolean, String: parameters only; check all, then apply all */
#define SET_OTHER(Name, CType, type, INT, STR)                                                 \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const CType values[], size_t nValues) {  \
        BEGIN("fmi3Set" #Name, SET_MASK);                                                      \
        const char *fn = "fmi3Set" #Name;                                                      \
        CHECK_ARRAYS(fn);                                                                      \
        tcpm_set_rights r = {1, S->state & (Instantiated | InitializationMode),                \
                             S->state & (Instantiated | InitializationMode | EventMode         \
                                         | StepMode)};                                         \
        for (size_t i = 0; i < nValueReferences; i++)                                          \
            if (core_check_other(&S->c, valueReferences[i], type, INT, STR, r, fn, S->msg,     \
                                 sizeof S->msg))                                               \
                return fail(S, fmi3Error);                                                     \
        for (size_t i = 0; i < nValueReferences; i++)                                          \
            core_set_other(&S->c, valueReferences[i], INT, STR);                               \
        return fmi3OK;                                                                         \
    }
SET_OTHER(Int32, fmi3Int32, V_I32, (int)values[i], NULL)
SET_OTHER(Boolean, fmi3Boolean, V_BOOL, values[i] ? 1 : 0, NULL)
SET_OTHER(String, fmi3String, V_STR, 0, values[i])

/* types the FMU has no variables of: any value reference is an error */
#define NO_SUCH_TYPE(Name, CType, Const)                                                       \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, CType values[], size_t nValues) {        \
        BEGIN("fmi3Get" #Name, GET_MASK);                                                      \
        (void)values; (void)nValues;                                                           \
        NEED(nValueReferences == 0, fn, "fmi3Get" #Name ": the FMU has no " #Name              \
             " variables (value reference %u)", valueReferences ? valueReferences[0] : 0u);    \
        return fmi3OK;                                                                         \
    }                                                                                          \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, Const CType values[], size_t nValues) {  \
        BEGIN("fmi3Set" #Name, SET_MASK);                                                      \
        (void)values; (void)nValues;                                                           \
        NEED(nValueReferences == 0, fn, "fmi3Set" #Name ": the FMU has no " #Name              \
             " variables (value reference %u)", valueReferences ? valueReferences[0] : 0u);    \
        return fmi3OK;                                                                         \
    }
#define CONST const
NO_SUCH_TYPE(Float32, fmi3Float32, CONST)
NO_SUCH_TYPE(Int8, fmi3Int8, CONST)
NO_SUCH_TYPE(UInt8, fmi3UInt8, CONST)
NO_SUCH_TYPE(Int16, fmi3Int16, CONST)
NO_SUCH_TYPE(UInt16, fmi3UInt16, CONST)
NO_SUCH_TYPE(UInt32, fmi3UInt32, CONST)
NO_SUCH_TYPE(Int64, fmi3Int64, CONST)
NO_SUCH_TYPE(UInt64, fmi3UInt64, CONST)

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    BEGIN("fmi3GetClock", GET_MASK);
    (void)values;
    NEED(nValueReferences == 0, fn, "fmi3GetClock: the FMU has no clocks (value reference %u)",
         valueReferences ? valueReferences[0] : 0u);
    return fmi3OK;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    BEGIN("fmi3SetClock", SET_MASK);
    (void)values;
    NEED(nValueReferences == 0, fn, "fmi3SetClock: the FMU has no clocks (value reference %u)",
         valueReferences ? valueReferences[0] : 0u);
    return fmi3OK;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    BEGIN("fmi3GetBinary", GET_MASK);
    (void)valueSizes; (void)values; (void)nValues;
    NEED(nValueReferences == 0, fn, "fmi3GetBinary: the FMU has no Binary variables "
         "(value reference %u)", valueReferences ? valueReferences[0] : 0u);
    return fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    BEGIN("fmi3SetBinary", SET_MASK);
    (void)valueSizes; (void)values; (void)nValues;
    NEED(nValueReferences == 0, fn, "fmi3SetBinary: the FMU has no Binary variables "
         "(value reference %u)", valueReferences ? valueReferences[0] : 0u);
    return fmi3OK;
}

/* ------------------------------------------------------------------ dependencies */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    BEGIN("fmi3GetNumberOfVariableDependencies", ANY);
    (void)valueReference; (void)nDependencies;
    logf_(S, fmi3Error, "fmi3GetNumberOfVariableDependencies: not provided (the dependencies "
          "are in the modelDescription's ModelStructure)");
    return fmi3Error;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    BEGIN("fmi3GetVariableDependencies", ANY);
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    logf_(S, fmi3Error, "fmi3GetVariableDependencies: not provided (the dependencies are in the "
          "modelDescription's ModelStructure)");
    return fmi3Error;
}

/* ------------------------------------------------------------------ FMU state */

#define STATE_MASK (Instantiated | InitializationMode | EventMode | ContinuousTimeMode \
                    | StepMode | Terminated)

/* the FMU-state calls of tcpm_core.h; W: the name of the state in their messages */
#define W "FMUState"
#define STATES_FAIL(call) if (call) return fail(S, fmi3Error)

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3GetFMUState", STATE_MASK);
    NOT_NULL(FMUState, "fmi3GetFMUState");
    STATES_FAIL(states_capture(&S->states, FMUState, S->me, S->state, &S->c, W,
                               "fmi3GetFMUState", S->msg, sizeof S->msg));
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN("fmi3SetFMUState", STATE_MASK);
    STATES_FAIL(states_restore(&S->states, FMUState, &S->c, &S->state, W, "fmi3SetFMUState",
                               S->msg, sizeof S->msg));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3FreeFMUState", STATE_MASK);
    NOT_NULL(FMUState, "fmi3FreeFMUState");
    STATES_FAIL(states_release(&S->states, FMUState, W, "fmi3FreeFMUState", S->msg,
                               sizeof S->msg));
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    BEGIN("fmi3SerializedFMUStateSize", STATE_MASK);
    NOT_NULL(size, "fmi3SerializedFMUStateSize");
    STATES_FAIL(states_own(&S->states, FMUState, W, "fmi3SerializedFMUStateSize", S->msg,
                           sizeof S->msg) < 0);
    *size = core_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    BEGIN("fmi3SerializeFMUState", STATE_MASK);
    NOT_NULL(serializedState, "fmi3SerializeFMUState");
    STATES_FAIL(states_write(&S->states, FMUState, serializedState, size, W,
                             "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", S->msg,
                             sizeof S->msg));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    BEGIN("fmi3DeserializeFMUState", STATE_MASK);
    NOT_NULL(serializedState, "fmi3DeserializeFMUState");
    NOT_NULL(FMUState, "fmi3DeserializeFMUState");
    STATES_FAIL(states_read(&S->states, FMUState, &S->c, serializedState, size, S->me,
                            STATE_MASK, W, "fmi3DeserializeFMUState", S->msg, sizeof S->msg));
    return fmi3OK;
}
#undef W

/* ------------------------------------------------------------------ derivatives */

#define DERIV_MASK (InitializationMode | EventMode | ContinuousTimeMode | StepMode | Terminated)

static fmi3Status derivative(Inst *S, const char *fn, const fmi3ValueReference unknowns[],
                             size_t nUnknowns, const fmi3ValueReference knowns[],
                             size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                             fmi3Float64 sensitivity[], size_t nSensitivity, int adjoint) {
    NEED(nUnknowns == 0 || unknowns, fn, "%s: unknowns is NULL", fn);
    NEED(nKnowns == 0 || knowns, fn, "%s: knowns is NULL", fn);
    size_t ns = adjoint ? nUnknowns : nKnowns, nr = adjoint ? nKnowns : nUnknowns;
    NEED(nSeed == ns, fn, "%s: nSeed = %zu, expected %zu", fn, nSeed, ns);
    NEED(nSensitivity == nr, fn, "%s: nSensitivity = %zu, expected %zu", fn, nSensitivity, nr);
    NEED(nSeed == 0 || seed, fn, "%s: seed is NULL", fn);
    NEED(nSensitivity == 0 || sensitivity, fn, "%s: sensitivity is NULL", fn);
    for (size_t i = 0; i < nr; i++) sensitivity[i] = 0.0;
    for (size_t i = 0; i < nUnknowns; i++) {
        for (size_t j = 0; j < nKnowns; j++) {
            double d;
            if (core_partial(&S->c, unknowns[i], knowns[j], &d, fn, S->msg, sizeof S->msg))
                return fail(S, fmi3Error);
            if (adjoint) sensitivity[j] += d * seed[i];
            else sensitivity[i] += d * seed[j];
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    BEGIN("fmi3GetDirectionalDerivative", DERIV_MASK);
    return derivative(S, "fmi3GetDirectionalDerivative", unknowns, nUnknowns, knowns, nKnowns,
                      seed, nSeed, sensitivity, nSensitivity, 0);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    BEGIN("fmi3GetAdjointDerivative", DERIV_MASK);
    return derivative(S, "fmi3GetAdjointDerivative", unknowns, nUnknowns, knowns, nKnowns,
                      seed, nSeed, sensitivity, nSensitivity, 1);
}

/* ------------------------------------------------------------------ configuration, clocks */

#define UNSUPPORTED(call, what)                                                                \
    {                                                                                          \
        BEGIN(call, ANY);                                                                      \
        logf_(S, fmi3Error, "%s: not supported (%s)", call, what);                             \
        return fmi3Error;                                                                      \
    }

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
    UNSUPPORTED("fmi3EnterConfigurationMode", "the FMU has no structural parameters")
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
    UNSUPPORTED("fmi3ExitConfigurationMode", "the FMU has no structural parameters")

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t n, fmi3Float64 i[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)i; (void)q;
    UNSUPPORTED("fmi3GetIntervalDecimal", "the FMU has no clocks")
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t n, fmi3UInt64 c[], fmi3UInt64 r[],
                                   fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)c; (void)r; (void)q;
    UNSUPPORTED("fmi3GetIntervalFraction", "the FMU has no clocks")
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s;
    UNSUPPORTED("fmi3GetShiftDecimal", "the FMU has no clocks")
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 c[], fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r;
    UNSUPPORTED("fmi3GetShiftFraction", "the FMU has no clocks")
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t n, const fmi3Float64 i[]) {
    (void)vr; (void)n; (void)i;
    UNSUPPORTED("fmi3SetIntervalDecimal", "the FMU has no clocks")
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r;
    UNSUPPORTED("fmi3SetIntervalFraction", "the FMU has no clocks")
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s;
    UNSUPPORTED("fmi3SetShiftDecimal", "the FMU has no clocks")
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 c[], const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r;
    UNSUPPORTED("fmi3SetShiftFraction", "the FMU has no clocks")
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
    UNSUPPORTED("fmi3EvaluateDiscreteStates", "the FMU has no clocks")
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "Scheduled Execution is not provided")
}

/* ------------------------------------------------------------------ Model Exchange */

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance,
                                    fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN("fmi3UpdateDiscreteStates", S->me ? EventMode : 0);
    /* no discrete states, no time events: every flag written on every call; the only events
     * are the limits of the model's range, where the simulation ends */
    int end = core_limit_reached(&S->c, "fmi3UpdateDiscreteStates", S->msg, sizeof S->msg);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = end ? fmi3True : fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return end ? fail(S, fmi3Warning) : fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN("fmi3EnterContinuousTimeMode", S->me ? EventMode : 0);
    S->state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    BEGIN("fmi3CompletedIntegratorStep", S->me ? ContinuousTimeMode : 0);
    (void)noSetFMUStatePriorToCurrentPoint;
    NOT_NULL(enterEventMode, "fmi3CompletedIntegratorStep");
    NOT_NULL(terminateSimulation, "fmi3CompletedIntegratorStep");
    /* a host that does not watch the event indicators still stops at the range limit */
    int end = core_limit_reached(&S->c, "fmi3CompletedIntegratorStep", S->msg, sizeof S->msg);
    *enterEventMode = fmi3False;
    *terminateSimulation = end ? fmi3True : fmi3False;
    return end ? fail(S, fmi3Warning) : fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN("fmi3SetTime", S->me ? (EventMode | ContinuousTimeMode) : 0);
    NEED(isfinite(time), fn, "fmi3SetTime: time = %g is not finite", time);
    S->c.time = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance,
                                   const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN("fmi3SetContinuousStates", S->me ? ContinuousTimeMode : 0);
    NEED(nContinuousStates == TCPM_NX, fn, "fmi3SetContinuousStates: nContinuousStates = %zu, "
         "the FMU has %d (%s)", nContinuousStates, TCPM_NX, TCPM_STATE_NAMES);
    NOT_NULL(continuousStates, "fmi3SetContinuousStates");
    if (core_set_states(&S->c, continuousStates, "fmi3SetContinuousStates", S->msg,
                        sizeof S->msg))
        return fail(S, fmi3Error);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN("fmi3GetContinuousStateDerivatives",
          S->me ? (InitializationMode | EventMode | ContinuousTimeMode | Terminated) : 0);
    NEED(nContinuousStates == TCPM_NX, fn, "fmi3GetContinuousStateDerivatives: "
         "nContinuousStates = %zu, the FMU has %d (%s)", nContinuousStates, TCPM_NX,
         TCPM_STATE_NAMES);
    NOT_NULL(derivatives, "fmi3GetContinuousStateDerivatives");
    if (core_derivatives(&S->c, derivatives, "fmi3GetContinuousStateDerivatives", S->msg,
                         sizeof S->msg))
        return fail(S, fmi3Error);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    BEGIN("fmi3GetEventIndicators",
          S->me ? (InitializationMode | EventMode | ContinuousTimeMode | Terminated) : 0);
    NEED(nEventIndicators == TCPM_NZ, fn, "fmi3GetEventIndicators: nEventIndicators = %zu, the "
         "FMU has %d", nEventIndicators, TCPM_NZ);
    NOT_NULL(eventIndicators, "fmi3GetEventIndicators");
    core_event_indicators(&S->c, eventIndicators);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN("fmi3GetContinuousStates",
          S->me ? (InitializationMode | EventMode | ContinuousTimeMode | Terminated) : 0);
    NEED(nContinuousStates == TCPM_NX, fn, "fmi3GetContinuousStates: nContinuousStates = %zu, "
         "the FMU has %d (%s)", nContinuousStates, TCPM_NX, TCPM_STATE_NAMES);
    NOT_NULL(continuousStates, "fmi3GetContinuousStates");
    core_get_states(&S->c, continuousStates);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    BEGIN("fmi3GetNominalsOfContinuousStates",
          S->me ? (Instantiated | EventMode | ContinuousTimeMode | Terminated) : 0);
    NEED(nContinuousStates == TCPM_NX, fn, "fmi3GetNominalsOfContinuousStates: "
         "nContinuousStates = %zu, the FMU has %d (%s)", nContinuousStates, TCPM_NX,
         TCPM_STATE_NAMES);
    NOT_NULL(nominals, "fmi3GetNominalsOfContinuousStates");
    for (int i = 0; i < TCPM_NX; i++) nominals[i] = TCPM_T_NOMINAL;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN("fmi3GetNumberOfEventIndicators", S->me ? ANY : 0);
    NOT_NULL(nEventIndicators, "fmi3GetNumberOfEventIndicators");
    *nEventIndicators = TCPM_NZ;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN("fmi3GetNumberOfContinuousStates", S->me ? ANY : 0);
    NOT_NULL(nContinuousStates, "fmi3GetNumberOfContinuousStates");
    *nContinuousStates = TCPM_NX;
    return fmi3OK;
}

/* ------------------------------------------------------------------ Co-Simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    BEGIN("fmi3EnterStepMode", 0);   /* no event mode in Co-Simulation */
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder = 0")
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    BEGIN("fmi3DoStep", S->me ? 0 : StepMode);
    const char *fn = "fmi3DoStep";
    (void)noSetFMUStatePriorToCurrentPoint;
    /* every output flag written, also on errors */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = S->c.time;
    double t = S->c.time, h = communicationStepSize;
    if (core_check_step(t, currentCommunicationPoint, h, S->stop_defined, S->stop_time, fn,
                        S->msg, sizeof S->msg))
        return fail(S, fmi3Error);
    int e = core_cs_step(&S->c, h, S->msg, sizeof S->msg);   /* rolled back on an error */
    if (e) {
        fmi3Status st = TCPM_CS_STATUS(e) ? fmi3Discard : fmi3Error;
        logf_(S, st, "step from t = %g s %s: %s", t, st == fmi3Discard ? "discarded" : "failed",
              S->msg);
        return st;
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = S->c.time;
    return fmi3OK;
}
