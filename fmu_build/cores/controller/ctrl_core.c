/* tcp-muscle controller core: the variable access of the FMI layer (fmi/tcpm_core.h) for the
 * sampled PID of tcpm_model.h; the layer's tcpm_common.c does the value-reference lookup, the
 * FMU states and the checks of the experiment and of a step.
 *
 * One Co-Simulation step is one sample: fmi3DoStep / fmi2DoStep from t with the step h equal to
 * the sample time CTRL_DT computes the command from the inputs set for t (the measured length
 * and the reference at t), advances the controller's state and holds the command as the output
 * for the interval [t, t + h]. Another step size is refused (fmi3Error / fmi2Error, a message
 * naming it): the discrete law, the load filter and the model step are those of CTRL_DT.
 * A measurement that is not finite or outside (0, CTRL_LENGTH_MAX] m is skipped: the command,
 * the integrator and the load estimate are held, the thermal model advances with the held
 * power, and the status output says so. A step whose values overflow (gains or limits far
 * outside any muscle's) keeps the state of its start and commands zero power (status 2). No
 * allocation after instantiation. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ctrl_gen.h"
#include "ctrl_shared.h"
#include "ctrl_sizes.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

/* variable kinds of this core (tcpm_vars.h) */
enum { C_TIME, C_LENGTH, C_REF, C_TAMB, C_OUT, C_PARAM, C_CONST, C_IOUT };
/* the Float64 outputs (C_OUT idx) and the Int32/Boolean ones (C_IOUT idx) */
enum { O_U, O_P, O_Y, O_R, O_RMAX, O_TGUARD, O_TEST, O_FEST };
enum { I_STATUS, I_NSKIPPED, I_GUARD };

static const double P_START[CTRL_NP] = CTRL_P_START;
static const double P_LO[CTRL_NP] = CTRL_P_LO;
static const double P_HI[CTRL_NP] = CTRL_P_HI;
static const int P_LO_OPEN[CTRL_NP] = CTRL_P_LO_OPEN;
static const char *const P_NAMES[CTRL_NP] = CTRL_P_NAMES;
static const char *const P_RANGE[CTRL_NP] = CTRL_P_RANGE;

#if CTRL_STRAIN
static const double STRAIN_LOADS[CTRL_STRAIN_N] = CTRL_STRAIN_LOADS;
static const double STRAIN_TEMPS[CTRL_STRAIN_N] = CTRL_STRAIN_TEMPS;
static const double STRAIN_DROP[CTRL_STRAIN_N - 1] = CTRL_STRAIN_DROP;
#endif

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

/* one generated function of scalars: n_in arguments, n_out results */
static void call(gen_fn f, const double *in, int n_in, double *out, int n_out) {
    casadi_int iw[CTRL_SZ_IW];
    double w[CTRL_SZ_W];
    const double *arg[CTRL_SZ_ARG];
    double *res[CTRL_SZ_RES];
    for (int i = 0; i < n_in; i++) arg[i] = &in[i];
    for (int i = 0; i < n_out; i++) res[i] = &out[i];
    f(arg, res, iw, w, 0);
}

static double model_step(double T, double P, double Tamb) {
    double in[4] = {T, P, Tamb, CTRL_DT}, out;
    call(ctrl_thermal_step, in, 4, &out, 1);
    return out;
}

#if CTRL_STRAIN
/* LoadFromLength.update: Newton in F of c(T, F) = y from the last raw estimate (four
 * iterations, stopped where the slope is not negative), clipped to [0, CTRL_F_MAX], then the
 * first-order filter */
static void load_update(tcpm_model *m, double y, double T) {
    double F = m->F_raw;
    for (int k = 0; k < 4; k++) {
        double in[2] = {T, F}, out[2];
        call(ctrl_load_slope, in, 2, out, 2);
        if (!(isfinite(out[0]) && out[1] < 0.0)) break;
        F = F - (out[0] - y) / out[1];
        F = F < 0.0 ? 0.0 : (F > CTRL_F_MAX ? CTRL_F_MAX : F);   /* np.clip */
    }
    if (isfinite(F)) m->F_raw = F;
    m->F = CTRL_LOAD_POLE * m->F + (1.0 - CTRL_LOAD_POLE) * m->F_raw;
}

/* StrainLimit.temperature: the tabulated strain-limit temperature [K] of load F [N]
 * (-inf: none allowed), interpolated less the interval's curvature error */
static double strain_temperature(double F) {
    return strain_table_temperature(STRAIN_LOADS, STRAIN_TEMPS, STRAIN_DROP, CTRL_STRAIN_N, F);
}
#endif

#if CTRL_DRIVE
static double resistance(double T, double c) {
    double in[2] = {T, c}, out;
    call(ctrl_resistance, in, 2, &out, 1);
    return out;
}
#endif

/* PID.update with the output limits [0, u_max] and the temperature guard (guard: T finite) */
static double pid_update(tcpm_model *m, double r, double y, double T, double u_max) {
    const double *p = m->p;
    double e = r - y;
    double P = p[P_KP] * (p[P_B] * r - y);
    if (p[P_TD] > 0) {
        double yp = m->have_prev ? m->y_prev : y;
        double a = p[P_TD] / (p[P_TD] + p[P_ND] * CTRL_DT);
        m->D = a * m->D - p[P_KP] * p[P_TD] / (p[P_TD] + p[P_ND] * CTRL_DT) * (y - yp);
    }
    m->y_prev = y;
    m->have_prev = 1;
    double v = P + m->I + m->D;
    double u = pymin(pymax(v, 0.0), u_max);
    if (m->guarded && isfinite(T))
        u = pymax(0.0, pymin(u, m->guard_hold + p[P_GGAIN] * (m->T_guard - T)));
    m->I += p[P_KP] * CTRL_DT / p[P_TI] * e + CTRL_DT / p[P_TT] * (u - v);
    return u;
}

/* one sample (PIDController.control with a length measurement) */
static void sample(tcpm_model *m) {
    const double *p = m->p;
    if (!(isfinite(m->length) && m->length > 0.0 && m->length <= CTRL_LENGTH_MAX)) {
        m->status = ST_SKIPPED;   /* command, integrator and load estimate held */
        if (m->n_skipped < 2147483647) m->n_skipped++;
        m->T_model = model_step(m->T_model, m->P, m->Tamb);
        return;
    }
    m->status = ST_OK;
    double y = (CTRL_L0 - m->length) / CTRL_L0;
    double T_use = m->T_model, T_best = T_use;
    m->y = y;
#if CTRL_STRAIN
    load_update(m, y, T_use);
    double T_s = strain_temperature(m->F + p[P_FMARGIN]);
    if (T_s < CTRL_T_MAX) {
        double T_lim = pymin(CTRL_T_MAX - p[P_TMARGIN], pymax(T_s - p[P_TMARGIN], CTRL_T_AMB));
        double in[2] = {T_lim, m->F};
        call(ctrl_contraction, in, 2, &m->r_max, 1);
        m->T_guard = T_lim;
        in[1] = CTRL_T_AMB;
        call(ctrl_hold_power, in, 2, &m->guard_hold, 1);
        m->guarded = 1;
    } else {
        m->r_max = INFINITY;
        m->guarded = 0;
    }
#else
    m->r_max = INFINITY;
    m->guarded = 0;
#endif
    double r = pymin(m->ref, m->r_max);
    m->r = r;
    double u_max = p[P_PMAX];
#if CTRL_DRIVE
    u_max = pymin(u_max, p[P_VMAX] * p[P_VMAX] / resistance(T_use, y));
#endif
    double u = pid_update(m, r, y, m->guarded ? T_use : NAN, u_max);
    double v = u;
#if CTRL_DRIVE
    double R = resistance(T_best, y);
    v = drive_voltage(u, R, p[P_VMAX], &u);
#else
    (void)T_best;
#endif
    m->u = v;
    m->P = u;
    m->T_model = model_step(m->T_model, u, m->Tamb);
}

/* ------------------------------------------------------------------ the core interface */

void core_init(tcpm_core *c) {
    tcpm_model *m = &c->m;
    memset(c, 0, sizeof *c);
    m->length = CTRL_START_LENGTH;
    m->ref = 0.0;
    m->Tamb = CTRL_T_AMB;
    memcpy(m->p, P_START, sizeof m->p);
    m->I = CTRL_U0;
    m->T_model = CTRL_T_AMB;
    m->F = m->F_raw = CTRL_F0;
    m->T_guard = CTRL_T_MAX;
    m->r_max = INFINITY;
}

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

int core_cs_step(tcpm_core *c, double h, char *msg, size_t n) {
    if (!(fabs(h - CTRL_DT) <= 1e-9 * CTRL_DT)) {
        snprintf(msg, n, "communicationStepSize = %.17g s is not the controller's sample time "
                 "dt = %.17g s; allowed: dt (one step is one sample; rebuild the controller "
                 "FMU with --dt for another)", h, CTRL_DT);
        return TCPM_RANGE;
    }
    tcpm_model before = c->m;
    sample(&c->m);
    const tcpm_model *m = &c->m;
    if (!(isfinite(m->u) && isfinite(m->P) && isfinite(m->I) && isfinite(m->D)
          && isfinite(m->T_model) && isfinite(m->F) && isfinite(m->F_raw)
          && isfinite(m->guard_hold) && !isnan(m->r) && !isnan(m->y))) {
        /* a value overflowed (gains or limits far outside any muscle's): the state of the
         * step's start, zero power, the status raised; never a NaN out */
        int skipped = c->m.n_skipped;
        c->m = before;
        c->m.n_skipped = skipped;
        c->m.u = c->m.P = 0.0;
        c->m.status = ST_FAILED;
        double T = model_step(c->m.T_model, 0.0, c->m.Tamb);
        if (isfinite(T)) c->m.T_model = T;
    }
    c->time += h;
    return 0;
}

/* ---- Model Exchange: not provided (TCPM_HAS_ME 0: instantiation refuses it) */

static int no_me(const char *fn, char *msg, size_t n) {
    snprintf(msg, n, "%s: the controller FMU provides Co-Simulation only", fn);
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
    snprintf(msg, n, "%s: the controller FMU provides no derivatives", fn);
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

/* ---- variable access */

static double out_value(const tcpm_model *m, int idx) {
    switch (idx) {
    case O_U: return m->u;
    case O_P: return m->P;
    case O_Y: return m->y;
    case O_R: return m->r;
    case O_RMAX: return m->guarded ? m->r_max : 1.0;   /* no cap: 1 (a full contraction) */
    case O_TGUARD: return m->guarded ? m->T_guard : CTRL_T_MAX;
    case O_TEST: return m->T_model;
    case O_FEST: return m->F;
    default: return 0.0;
    }
}

int core_get_real(tcpm_core *c, unsigned vr, double *v, const char *fn, char *msg, size_t n) {
    const tcpm_var *x = core_var(vr, V_F64, fn, msg, n);
    if (!x) return E_VR;
    const tcpm_model *m = &c->m;
    switch (x->kind) {
    case C_TIME: *v = c->time; return 0;
    case C_LENGTH: *v = m->length; return 0;
    case C_REF: *v = m->ref; return 0;
    case C_TAMB: *v = m->Tamb; return 0;
    case C_OUT: *v = out_value(m, x->idx); return 0;
    case C_PARAM: *v = m->p[x->idx]; return 0;
    default: *v = x->f64; return 0;
    }
}

static int check_param(int i, double v, const char *fn, char *msg, size_t n) {
    int ok = isfinite(v) && (P_LO_OPEN[i] ? v > P_LO[i] : v >= P_LO[i]) && v <= P_HI[i];
    if (!ok) {
        snprintf(msg, n, "%s: parameter %s = %.17g is out of range; allowed: %s", fn, P_NAMES[i],
                 v, P_RANGE[i]);
        return E_VALUE;
    }
    return 0;
}

int core_check_real(const tcpm_core *c, unsigned vr, double v, tcpm_set_rights rights,
                    const char *fn, char *msg, size_t n) {
    (void)c;
    const tcpm_var *x = core_var(vr, V_F64, fn, msg, n);
    if (!x) return E_VR;
    switch (x->kind) {
    case C_LENGTH:   /* a measurement: any value; one that is not usable is skipped */
        if (!rights.inputs) break;
        return 0;
    case C_REF:
    case C_TAMB:
        if (!rights.inputs) break;
        if (x->kind == C_REF ? !isfinite(v)
                             : !(isfinite(v) && CTRL_T_MIN <= v && v <= CTRL_T_MAX_MODEL)) {
            snprintf(msg, n, "%s: input %s = %.17g is %s; allowed: %s", fn, x->name, v,
                     isfinite(v) ? "out of range" : "not finite", x->range);
            return E_VALUE;
        }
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
        snprintf(msg, n, "%s: %s (value reference %u) is not settable", fn, x->name, vr);
        return E_FORBIDDEN;
    }
    snprintf(msg, n, "%s: input %s cannot be set in this state", fn, x->name);
    return E_FORBIDDEN;
}

void core_set_real(tcpm_core *c, unsigned vr, double v) {
    const tcpm_var *x = &TCPM_VARS[vr];
    tcpm_model *m = &c->m;
    switch (x->kind) {
    case C_LENGTH: m->length = v; break;
    case C_REF: m->ref = v; break;
    case C_TAMB: m->Tamb = v; break;
    case C_PARAM: m->p[x->idx] = v; break;
    default: break;
    }
}

int core_get_int(tcpm_core *c, unsigned vr, int type, int *v, const char *fn, char *msg,
                 size_t n) {
    const tcpm_var *x = core_var(vr, type, fn, msg, n);
    if (!x) return E_VR;
    const tcpm_model *m = &c->m;
    if (x->kind != C_IOUT) {
        *v = x->i32;
        return 0;
    }
    *v = x->idx == I_STATUS ? m->status : x->idx == I_NSKIPPED ? m->n_skipped : m->guarded;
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
    snprintf(msg, n, "%s: %s (value reference %u) is not settable", fn, x->name, vr);
    return E_FORBIDDEN;
}

void core_set_other(tcpm_core *c, unsigned vr, int v, const char *s) {
    (void)c; (void)vr; (void)v; (void)s;
}

#define BAD(...) do { snprintf(msg, n, __VA_ARGS__); return E_VALUE; } while (0)

int core_check_state(tcpm_core *self, const tcpm_core *state, const char *fn, char *msg,
                     size_t n) {
    (void)self;
    const tcpm_model *m = &state->m;
    if (!isfinite(state->time)) BAD("%s: the state's time %g is not finite", fn, state->time);
    if (!isfinite(m->ref)) BAD("%s: the state's contraction_ref = %g is not finite", fn, m->ref);
    if (!(isfinite(m->Tamb) && CTRL_T_MIN <= m->Tamb && m->Tamb <= CTRL_T_MAX_MODEL))
        BAD("%s: the state's T_amb = %g K is out of range; allowed: [%g, %g] K", fn, m->Tamb,
            CTRL_T_MIN, CTRL_T_MAX_MODEL);
    for (int i = 0; i < CTRL_NP; i++)
        if (check_param(i, m->p[i], fn, msg, n)) return E_VALUE;
    const double fin[] = {m->I, m->D, m->T_model, m->F, m->F_raw, m->u, m->P, m->guard_hold,
                          m->T_guard};
    for (size_t i = 0; i < sizeof fin / sizeof fin[0]; i++)
        if (!isfinite(fin[i])) BAD("%s: the state's controller value %zu = %g is not finite",
                                   fn, i, fin[i]);
    if (!(m->u >= 0.0 && m->P >= 0.0 && m->F >= 0.0 && m->F_raw >= 0.0 && m->T_model > 0.0))
        BAD("%s: the state's command, load estimate or model temperature is out of range", fn);
    if ((m->have_prev != 0 && m->have_prev != 1) || (m->guarded != 0 && m->guarded != 1)
        || (m->status != ST_OK && m->status != ST_SKIPPED && m->status != ST_FAILED)
        || m->n_skipped < 0)
        BAD("%s: the state's flags are not those of a controller state", fn);
    if (isnan(m->y) || isnan(m->r) || isnan(m->r_max) || isnan(m->y_prev))
        BAD("%s: the state holds a NaN contraction", fn);
    return 0;
}
