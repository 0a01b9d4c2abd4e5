/* tcp-muscle controller cores: the part of the core interface (fmi/tcpm_core.h) that the PID
 * core (ctrl_core.c) and the MPC core (mpcctl_core.c) share beyond cs_only_core.h: their
 * variable kinds, the strain-limit table, the call of a generated function of scalars (and the
 * resistance's), a step (one sample, up to the core's own sample, step_finite, failed_step),
 * the setter's checks (check_real), the check of a deserialized state (its time, inputs and
 * parameters, then the core's own check_state_values) and the access of the Float64
 * variables (up to the core's own outputs, out_value).
 * Included once by each, with defined before it CS_ONLY_ATTACHES_NOTHING and CS_ONLY_NP
 * (cs_only_core.h) and CTRL_MEASURES_T_R (1: the core's tcpm_model has the inputs T_meas and
 * R_meas, the measured temperature and resistance of the MPC's self-sensing; 0: the length
 * only); the rest of cs_only_core.h's settings are the same for both: the messages name "the
 * controller FMU", the parameter table is tcpm_config.h's CTRL_P_* (every upper bound
 * included). */
#ifndef CTRL_INTERFACE_H
#define CTRL_INTERFACE_H

#include <math.h>
#include <stdio.h>

#include "ctrl_gen.h"
#include "ctrl_sizes.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#ifndef CTRL_MEASURES_T_R
#error "define CTRL_MEASURES_T_R (0 or 1) before including ctrl_interface.h"
#endif

#define CS_ONLY_FMU "the controller FMU"
#define CS_ONLY_PARAM(table) CTRL_P_##table
#define CS_ONLY_HI_OPEN 0
#include "cs_only_core.h"

/* the variable kinds (tcpm_vars.h): the PID's are controller_fmu.KINDS, the MPC's MPC_KINDS
 * add the measured temperature and resistance C_TMEAS, C_RMEAS */
enum { C_TIME, C_LENGTH, C_REF, C_TAMB, C_OUT, C_PARAM, C_CONST, C_IOUT, C_TMEAS, C_RMEAS };

#if CTRL_STRAIN
/* the strain-limit table (ctrl_shared.h, strain_table_temperature) */
static const double STRAIN_LOADS[CTRL_STRAIN_N] = CTRL_STRAIN_LOADS;
static const double STRAIN_TEMPS[CTRL_STRAIN_N] = CTRL_STRAIN_TEMPS;
static const double STRAIN_DROP[CTRL_STRAIN_N - 1] = CTRL_STRAIN_DROP;
#endif

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

/* one generated function of scalars: n_in arguments, n_out results */
static inline void call(gen_fn f, const double *in, int n_in, double *out, int n_out) {
    casadi_int iw[CTRL_SZ_IW];
    double w[CTRL_SZ_W];
    const double *arg[CTRL_SZ_ARG];
    double *res[CTRL_SZ_RES];
    for (int i = 0; i < n_in; i++) arg[i] = &in[i];
    for (int i = 0; i < n_out; i++) res[i] = &out[i];
    f(arg, res, iw, w, 0);
}

/* one generated function of two scalars a, b with one result */
static inline double call2(gen_fn f, double a, double b) {
    double in[2] = {a, b}, out;
    call(f, in, 2, &out, 1);
    return out;
}

#if CTRL_DRIVE
/* the model's resistance [Ohm] at the temperature T [K] and the contraction c [1] */
static double resistance(double T, double c) { return call2(ctrl_resistance, T, c); }
#endif

/* ---- a Co-Simulation step: one sample */

/* the core's own (defined in it): one sample (the inputs set for t in, the command over
 * [t, t + dt] and the state at t + dt out); whether every value a step leaves that an output
 * or the next step reads is finite; a step whose values overflowed undone from the state of
 * its start, before (zero power, status ST_FAILED: never a NaN out) */
static void sample(tcpm_model *m);
static int step_finite(const tcpm_model *m);
static void failed_step(tcpm_model *m, const tcpm_model *before);

/* a step of h = CTRL_DT [s]; another h is refused (TCPM_RANGE with the message, nothing
 * changed) */
int core_cs_step(tcpm_core *c, double h, char *msg, size_t n) {
    if (!(fabs(h - CTRL_DT) <= 1e-9 * CTRL_DT)) {
        snprintf(msg, n, "communicationStepSize = %.17g s is not the controller's sample time "
                 "dt = %.17g s; allowed: dt (one step is one sample; rebuild the controller "
                 "FMU with --dt for another)", h, CTRL_DT);
        return TCPM_RANGE;
    }
    tcpm_model before = c->m;
    sample(&c->m);
    if (!step_finite(&c->m)) failed_step(&c->m, &before);
    c->time += h;
    return 0;
}

/* ---- the setter's checks */

static int check_real(const tcpm_var *x, unsigned vr, double v, tcpm_set_rights rights,
                      const char *fn, char *msg, size_t n) {
    switch (x->kind) {
    case C_LENGTH:   /* a measurement: any value; one that is not usable is skipped */
    case C_TMEAS:
    case C_RMEAS:
        if (!rights.inputs) break;
        return 0;
    case C_REF:
    case C_TAMB:
        if (!rights.inputs) break;
        if (x->kind == C_REF ? !isfinite(v)
                             : !(isfinite(v) && CTRL_T_MIN <= v && v <= CTRL_T_MAX_MODEL))
            return input_out_of_range(x, v, fn, msg, n);
        return 0;
    case C_PARAM:
        if (!rights.tunable) {
            snprintf(msg, n, "%s: tunable parameter '%s' cannot be set in this state", fn,
                     x->name);
            return E_FORBIDDEN;
        }
        return check_param(x->idx, v, fn, msg, n);
    case C_CONST:
        snprintf(msg, n, "%s: %s = %.17g is compiled into this controller FMU (requested %.17g); "
                 "rebuild it with 'tcp-muscle build-controller-fmu' for another value", fn,
                 x->name, x->f64, v);
        return E_FORBIDDEN;
    default:
        return not_settable(x, vr, fn, msg, n);
    }
    return input_not_now(x, fn, msg, n);
}

/* ---- a deserialized state's check */

/* the core's own (defined in it): the state's values beyond its time, inputs and parameters
 * (0, or E_VALUE with the message) */
static int check_state_values(const tcpm_model *m, const char *fn, char *msg, size_t n);

/* the state's time, inputs contraction_ref and T_amb and tunable parameters in range, then the
 * core's own values */
int core_check_state(tcpm_core *self, const tcpm_core *state, const char *fn, char *msg,
                     size_t n) {
    (void)self;
    const tcpm_model *m = &state->m;
    if (!isfinite(state->time)) BAD("%s: the state's time %g is not finite", fn, state->time);
    if (!isfinite(m->ref)) BAD("%s: the state's contraction_ref = %g is not finite", fn, m->ref);
    if (!(isfinite(m->Tamb) && CTRL_T_MIN <= m->Tamb && m->Tamb <= CTRL_T_MAX_MODEL))
        BAD("%s: the state's T_amb = %g K is out of range; allowed: [%g, %g] K", fn, m->Tamb,
            CTRL_T_MIN, CTRL_T_MAX_MODEL);
    for (int i = 0; i < CS_ONLY_NP; i++)
        if (check_param(i, m->p[i], fn, msg, n)) return E_VALUE;
    return check_state_values(m, fn, msg, n);
}

/* ---- variable access */

/* the core's own (defined in it): the Float64 output idx (C_OUT) of the state m */
static double out_value(const tcpm_model *m, int idx);

int core_get_real(tcpm_core *c, unsigned vr, double *v, const char *fn, char *msg, size_t n) {
    const tcpm_var *x = core_var(vr, V_F64, fn, msg, n);
    if (!x) return E_VR;
    const tcpm_model *m = &c->m;
    switch (x->kind) {
    case C_TIME: *v = c->time; return 0;
    case C_LENGTH: *v = m->length; return 0;
#if CTRL_MEASURES_T_R
    case C_TMEAS: *v = m->T_meas; return 0;
    case C_RMEAS: *v = m->R_meas; return 0;
#endif
    case C_REF: *v = m->ref; return 0;
    case C_TAMB: *v = m->Tamb; return 0;
    case C_OUT: *v = out_value(m, x->idx); return 0;
    case C_PARAM: *v = m->p[x->idx]; return 0;
    default: *v = x->f64; return 0;
    }
}

void core_set_real(tcpm_core *c, unsigned vr, double v) {
    const tcpm_var *x = &TCPM_VARS[vr];
    tcpm_model *m = &c->m;
    switch (x->kind) {
    case C_LENGTH: m->length = v; break;
#if CTRL_MEASURES_T_R
    case C_TMEAS: m->T_meas = v; break;
    case C_RMEAS: m->R_meas = v; break;
#endif
    case C_REF: m->ref = v; break;
    case C_TAMB: m->Tamb = v; break;
    case C_PARAM: m->p[x->idx] = v; break;
    default: break;
    }
}

#endif
