/* tcp-muscle Co-Simulation-only cores: the part of the core interface (fmi/tcpm_core.h) that is
 * the same for every core without Model Exchange: the PID controller's ctrl_core.c, the MPC
 * controller's mpcctl_core.c (through ctrl_interface.h) and the joint's joint_core.c. Each of
 * them includes this header once, after tcpm_config.h and tcpm_core.h, and defines before it
 *   CS_ONLY_FMU               the FMU's name in messages, a string literal ("the joint FMU");
 *   CS_ONLY_ATTACHES_NOTHING  1 when the core attaches nothing to an instance and checks
 *                             nothing at the end of initialization (then core_open, core_close,
 *                             core_restore and core_exit_init are those here), 0 when it has
 *                             its own;
 *   CS_ONLY_NP                the number of parameters (the core's P_* enum);
 *   CS_ONLY_PARAM(table)      the name of tcpm_config.h's parameter table (START, LO, HI,
 *                             LO_OPEN, NAMES, RANGE, HI_OPEN), e.g. JOINT_P_##table;
 *   CS_ONLY_HI_OPEN           1 when the table has HI_OPEN (upper bounds that may be
 *                             excluded), 0 when every upper bound is included.
 * Here: those four instance functions, the Model Exchange functions (refused: TCPM_HAS_ME 0,
 * instantiation refuses Model Exchange already), the parameter table and its range check, the
 * messages of a refused setter, core_check_real up to the core's own check_real, and the
 * Int32/Boolean/String access of a core with no settable variable of those types (core_get_int
 * up to the core's own int_value). */
#ifndef CS_ONLY_CORE_H
#define CS_ONLY_CORE_H

#include <math.h>
#include <stdio.h>

#include "tcpm_core.h"

#ifndef CS_ONLY_FMU
#error "define CS_ONLY_FMU (the FMU's name in messages) before including cs_only_core.h"
#endif
#if !defined CS_ONLY_ATTACHES_NOTHING || !defined CS_ONLY_NP || !defined CS_ONLY_PARAM \
    || !defined CS_ONLY_HI_OPEN
#error "define CS_ONLY_ATTACHES_NOTHING, CS_ONLY_NP, CS_ONLY_PARAM and CS_ONLY_HI_OPEN first"
#endif

/* the parameters: start values, ranges and names (P_* order) */
static const double P_START[CS_ONLY_NP] = CS_ONLY_PARAM(START);
static const double P_LO[CS_ONLY_NP] = CS_ONLY_PARAM(LO);
static const double P_HI[CS_ONLY_NP] = CS_ONLY_PARAM(HI);
static const int P_LO_OPEN[CS_ONLY_NP] = CS_ONLY_PARAM(LO_OPEN);
#if CS_ONLY_HI_OPEN
static const int P_HI_OPEN[CS_ONLY_NP] = CS_ONLY_PARAM(HI_OPEN);
#endif
static const char *const P_NAMES[CS_ONLY_NP] = CS_ONLY_PARAM(NAMES);
static const char *const P_RANGE[CS_ONLY_NP] = CS_ONLY_PARAM(RANGE);

/* a failed check of a deserialized state: the message, E_VALUE (in core_check_state) */
#define BAD(...) do { snprintf(msg, n, __VA_ARGS__); return E_VALUE; } while (0)

/* ---- the instance */

#if CS_ONLY_ATTACHES_NOTHING
int core_open(tcpm_core *c, const char *resources, char *msg, size_t n) {
    (void)c; (void)resources;
    if (n) msg[0] = '\0';
    return 0;
}

void core_close(tcpm_core *c) { (void)c; }

void core_restore(tcpm_core *c, const tcpm_core *state) { *c = *state; }

int core_exit_init(tcpm_core *c, const char *fn, char *msg, size_t n) {
    (void)c; (void)fn; (void)msg; (void)n;
    return 0;   /* every value was checked when it was set */
}
#endif

/* ---- Model Exchange: not provided */

static int no_me(const char *fn, char *msg, size_t n) {
    snprintf(msg, n, "%s: " CS_ONLY_FMU " provides Co-Simulation only", fn);
    return E_FORBIDDEN;
}

int core_derivatives(tcpm_core *c, double der[], const char *fn, char *msg, size_t n) {
    (void)c; (void)der;
    return no_me(fn, msg, n);
}

int core_derivative(tcpm_core *c, double *der, const char *fn, char *msg, size_t n) {
    (void)c; (void)der;
    return no_me(fn, msg, n);
}

void core_get_states(const tcpm_core *c, double x[]) { (void)c; (void)x; }

int core_set_states(tcpm_core *c, const double x[], const char *fn, char *msg, size_t n) {
    (void)c; (void)x;
    return no_me(fn, msg, n);
}

int core_partial(tcpm_core *c, unsigned unknown, unsigned known, double *d, const char *fn,
                 char *msg, size_t n) {
    (void)c; (void)unknown; (void)known;
    *d = 0.0;
    snprintf(msg, n, "%s: " CS_ONLY_FMU " provides no derivatives", fn);
    return E_FORBIDDEN;
}

int core_state_finite(double v, const char *fn, char *msg, size_t n) {
    (void)v;
    return no_me(fn, msg, n);
}

void core_event_indicators(tcpm_core *c, double z[TCPM_NZ]) {
    (void)c;
    for (int i = 0; i < TCPM_NZ; i++) z[i] = 1.0;
}

int core_limit_reached(tcpm_core *c, const char *fn, char *msg, size_t n) {
    (void)c; (void)fn; (void)msg; (void)n;
    return 0;
}

int core_check_start(const tcpm_core *c, const char *fn, char *msg, size_t n) {
    (void)c; (void)fn; (void)msg; (void)n;
    return 0;
}

/* ---- a refused setter: the message, the code */

/* the input x set to v, which is not finite or outside x->range: E_VALUE */
static inline int input_out_of_range(const tcpm_var *x, double v, const char *fn, char *msg,
                                     size_t n) {
    snprintf(msg, n, "%s: input %s = %.17g is %s; allowed: %s", fn, x->name, v,
             isfinite(v) ? "out of range" : "not finite", x->range);
    return E_VALUE;
}

/* the input x set where inputs cannot be set: E_FORBIDDEN */
static inline int input_not_now(const tcpm_var *x, const char *fn, char *msg, size_t n) {
    snprintf(msg, n, "%s: input %s cannot be set in this state", fn, x->name);
    return E_FORBIDDEN;
}

/* x (value reference vr), which no setter may change: E_FORBIDDEN */
static inline int not_settable(const tcpm_var *x, unsigned vr, const char *fn, char *msg,
                               size_t n) {
    snprintf(msg, n, "%s: %s (value reference %u) is not settable", fn, x->name, vr);
    return E_FORBIDDEN;
}

/* the parameter i (P_*) set to v: 0 inside its range (finite, P_LO_OPEN: the lower bound
 * excluded, P_HI_OPEN: the upper one), else E_VALUE with the range's text */
static inline int check_param(int i, double v, const char *fn, char *msg, size_t n) {
#if CS_ONLY_HI_OPEN
    int hi_open = P_HI_OPEN[i];
#else
    int hi_open = 0;
#endif
    int ok = isfinite(v) && (P_LO_OPEN[i] ? v > P_LO[i] : v >= P_LO[i])
             && (hi_open ? v < P_HI[i] : v <= P_HI[i]);
    if (!ok) {
        snprintf(msg, n, "%s: parameter %s = %.17g is out of range; allowed: %s", fn, P_NAMES[i],
                 v, P_RANGE[i]);
        return E_VALUE;
    }
    return 0;
}

/* ---- Float64 settings: the variable looked up, then the core's own check of the value */

/* the core's own (defined in it): 0 when x (value reference vr) may be set to v with the
 * rights, else a code with the message */
static int check_real(const tcpm_var *x, unsigned vr, double v, tcpm_set_rights rights,
                      const char *fn, char *msg, size_t n);

int core_check_real(const tcpm_core *c, unsigned vr, double v, tcpm_set_rights rights,
                    const char *fn, char *msg, size_t n) {
    (void)c;
    const tcpm_var *x = core_var(vr, V_F64, fn, msg, n);
    if (!x) return E_VR;
    return check_real(x, vr, v, rights, fn, msg, n);
}

/* ---- Int32, Boolean and String variables: outputs, constants and strings only */

/* the core's own (defined in it): the value of the Int32/Boolean variable x of the state m */
static int int_value(const tcpm_model *m, const tcpm_var *x);

int core_get_int(tcpm_core *c, unsigned vr, int type, int *v, const char *fn, char *msg,
                 size_t n) {
    const tcpm_var *x = core_var(vr, type, fn, msg, n);
    if (!x) return E_VR;
    *v = int_value(&c->m, x);
    return 0;
}

int core_get_string(tcpm_core *c, unsigned vr, const char **v, const char *fn, char *msg,
                    size_t n) {
    (void)c;
    const tcpm_var *x = core_var(vr, V_STR, fn, msg, n);
    if (!x) return E_VR;
    *v = x->str;
    return 0;
}

int core_check_other(tcpm_core *c, unsigned vr, int type, int v, const char *s,
                     tcpm_set_rights rights, const char *fn, char *msg, size_t n) {
    (void)c; (void)v; (void)s; (void)rights;
    const tcpm_var *x = core_var(vr, type, fn, msg, n);
    if (!x) return E_VR;
    return not_settable(x, vr, fn, msg, n);
}

void core_set_other(tcpm_core *c, unsigned vr, int v, const char *s) {
    (void)c; (void)vr; (void)v; (void)s;
}

#endif
