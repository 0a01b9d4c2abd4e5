/* tcp-muscle FMI layer: the muscle cores' variable access, shared by the FMI layers (the part
 * common to every core is tcpm_common.c). See tcpm_core.h. */
#include "tcpm_core.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tcpm_config.h"

/* x as Python's repr writes it: the shortest text that reads back as x, with ".0" on integers */
static const char *repr(double x, char buf[32]) {
    for (int p = 1; p <= 17; p++) {
        snprintf(buf, 32, "%.*g", p, x);
        if (!isfinite(x) || strtod(buf, NULL) == x) break;
    }
    if (isfinite(x) && !strpbrk(buf, ".e")) strcat(buf, ".0");
    return buf;
}

void core_init(tcpm_core *c) {
    tcpm_init(&c->m);
    c->time = 0.0;
}

int core_open(tcpm_core *c, const char *resources, char *msg, size_t n) {
    if (n) msg[0] = '\0';
    return tcpm_open(&c->m, resources, msg, n);
}

void core_close(tcpm_core *c) { tcpm_close(&c->m); }

void core_restore(tcpm_core *c, const tcpm_core *state) {
    c->time = state->time;
    tcpm_restore(&c->m, &state->m);
}

int core_exit_init(tcpm_core *c, const char *fn, char *msg, size_t n) {
    int e = core_check_start(c, fn, msg, n);
    if (e) return e;
    char inner[TCPM_MSG];
    e = tcpm_check_all(&c->m, inner, sizeof inner);
    if (e) snprintf(msg, n, "%s: %s", fn, inner);
    return e;
}

/* the thermal model at the present state: the contraction it needs (the equilibrium solved,
 * and its sensitivities with partials: dc[0] = dc/dT, dc[1] = dc/dF, else 0) first */
static inline int heat(tcpm_core *c, int partials, tcpm_heat *h, double dc[2], const char *fn,
                char *msg, size_t n) {
    tcpm_model *m = &c->m;
    double cv = 0.0;
    dc[0] = dc[1] = 0.0;
    if (tcpm_needs_contraction(m)) {
        char inner[TCPM_MSG];
        int e = partials ? tcpm_sensitivities(m, inner, sizeof inner)
                         : tcpm_solve(m, inner, sizeof inner);
        if (e) {
            snprintf(msg, n, "%s: the heating power needs the contraction (R_contraction != 0), "
                     "and the coil equilibrium failed: %s", fn, inner);
            return e;
        }
        cv = m->y[Y_CONTRACTION];
        if (partials) {
            dc[0] = m->dy_dT[Y_CONTRACTION];
            dc[1] = m->dy_dF[Y_CONTRACTION];
        }
    }
    tcpm_thermal(m, cv, partials, h);
    if (TCPM_DRIVE != 0 && isfinite(h->e[E_R]) && !(h->e[E_R] > 0.0)) {
        snprintf(msg, n, "%s: resistance R = %g Ohm at T = %.17g K, contraction = %g is not "
                 "positive; allowed: R > 0 (1 + alpha_R (T - T_ref) > 0 and 1 + R_contraction "
                 "c > 0)", fn, h->e[E_R], m->T, cv);
        return TCPM_RANGE;
    }
    return 0;
}

/* a thermal value that is not finite: the message (naming it) and TCPM_RANGE */
static int not_finite(const tcpm_core *c, const char *name, double v, const char *fn, char *msg,
                      size_t n) {
    const char *why = tcpm_error(&c->m);
    snprintf(msg, n, "%s: %s = %g is not finite at T = %.17g K%s%s", fn, name, v, c->m.T,
             why ? ": " : "", why ? why : "");
    return TCPM_RANGE;
}

int core_derivatives(tcpm_core *c, double der[], const char *fn, char *msg, size_t n) {
    tcpm_heat h;
    double dc[2];
    int e = heat(c, 0, &h, dc, fn, msg, n);
    if (e) return e;
    for (int i = 0; i < TCPM_NX; i++) {
        der[i] = h.der[i];
        if (!isfinite(der[i])) return not_finite(c, i ? "der(T_surface)" : "der(T)", der[i], fn,
                                                 msg, n);
    }
    return 0;
}

int core_derivative(tcpm_core *c, double *der, const char *fn, char *msg, size_t n) {
    double d[2];
    int e = core_derivatives(c, d, fn, msg, n);
    *der = d[0];
    return e;
}

void core_get_states(const tcpm_core *c, double x[]) {
    x[0] = c->m.T;
    if (TCPM_NX > 1) x[1] = c->m.Ts;
}

int core_set_states(tcpm_core *c, const double x[], const char *fn, char *msg, size_t n) {
    for (int i = 0; i < TCPM_NX; i++)
        if (core_state_finite(x[i], fn, msg, n)) return E_VALUE;
    core_set_real(c, TCPM_VR_T, x[0]);
    if (TCPM_NX > 1) c->m.Ts = x[1];
    return 0;
}

static int cs_step(tcpm_core *c, double h, char *msg, size_t n) {
    tcpm_model *m = &c->m;
    double cv = 0.0, dc_dT = 0.0, x[2];
    if (tcpm_needs_contraction(m)) {   /* linear in T over the step, from its start */
        int e = tcpm_sensitivities(m, msg, n);
        if (e) return e;
        cv = m->y[Y_CONTRACTION];
        dc_dT = m->dy_dT[Y_CONTRACTION];
    }
    tcpm_cs_step(m, cv, dc_dT, h, x);
    if (!isfinite(x[0]) || (TCPM_NX > 1 && !isfinite(x[1]))) {
        const char *why = tcpm_error(m);
        snprintf(msg, n, "the temperature after the step is not finite%s%s", why ? ": " : "",
                 why ? why : "");
        return why ? TCPM_ERROR : TCPM_RANGE;
    }
    core_set_real(c, TCPM_VR_T, x[0]);
    if (TCPM_NX > 1) m->Ts = x[1];
    return tcpm_solve(m, msg, n);
}

int core_cs_step(tcpm_core *c, double h, char *msg, size_t n) {
    tcpm_core saved = *c;
    double t = c->time;
    int e = cs_step(c, h, msg, n);
    if (e) {
        core_restore(c, &saved);   /* roll back to the step start */
        return e;
    }
    c->time = t + h;
    return 0;
}

int core_get_real(tcpm_core *c, unsigned vr, double *out, const char *fn, char *msg, size_t n) {
    const tcpm_var *v = core_var(vr, V_F64, fn, msg, n);
    if (!v) return E_VR;
    tcpm_model *m = &c->m;
    tcpm_heat h;
    double dc[2];
    int e;
    switch (v->kind) {
    case K_TIME: *out = c->time; return 0;
    case K_P: *out = m->P; return 0;
    case K_F: *out = m->F; return 0;
    case K_TAMB: *out = m->Tamb; return 0;
    case K_T: *out = m->T; return 0;
    case K_TS: *out = m->Ts; return 0;
    case K_DER:
    case K_DER_TS:
    case K_LOSS:
    case K_ELEC:
        e = heat(c, 0, &h, dc, fn, msg, n);
        if (e) return e;
        *out = v->kind == K_DER ? h.der[0] : v->kind == K_DER_TS ? h.der[1]
             : v->kind == K_LOSS ? h.loss : h.e[v->idx];
        if (!isfinite(*out)) return not_finite(c, v->name, *out, fn, msg, n);
        return 0;
    case K_OUT:
        e = tcpm_solve(m, msg, n);
        if (e) return e;
        *out = m->y[v->idx];
        return 0;
    case K_PARAM:
    case K_FIXED: *out = tcpm_param(m, v->idx); return 0;
    case K_EVENT: {
        double z[TCPM_NZ];
        core_event_indicators(c, z);
        *out = z[v->idx];
        return 0;
    }
    default: *out = v->f64; return 0;
    }
}

/* a parameter may be set: tunable ones until termination, fixed ones before the end of
 * initialization (FMI 3.0 2.4.7.4: not even to the present value afterwards) */
static int param_rights(const tcpm_var *v, tcpm_set_rights rights, const char *fn, char *msg,
                        size_t n) {
    if (v->kind == K_PARAM ? !rights.tunable : !rights.state) {
        snprintf(msg, n, "%s: %s parameter '%s' cannot be set in this state%s", fn,
                 v->kind == K_PARAM ? "tunable" : "fixed", v->name,
                 v->kind == K_PARAM ? "" : " (variability fixed: before the end of "
                 "initialization only)");
        return E_FORBIDDEN;
    }
    return 0;
}

static int check_param(const tcpm_core *c, const tcpm_var *v, double x, const char *s,
                       tcpm_set_rights rights, const char *fn, char *msg, size_t n) {
    int e = param_rights(v, rights, fn, msg, n);
    if (e) return e;
    char inner[TCPM_MSG];
    if (tcpm_check_param((tcpm_model *)&c->m, v->idx, x, s, !rights.state, inner,
                         sizeof inner)) {
        snprintf(msg, n, "%s: %s", fn, inner);
        return E_VALUE;
    }
    return 0;
}

int core_check_real(const tcpm_core *c, unsigned vr, double x, tcpm_set_rights rights,
                    const char *fn, char *msg, size_t n) {
    const tcpm_var *v = core_var(vr, V_F64, fn, msg, n);
    if (!v) return E_VR;
    switch (v->kind) {
    case K_P:
    case K_F:
    case K_TAMB:
        if (!rights.inputs) {
            snprintf(msg, n, "%s: input %s cannot be set in this state", fn, v->name);
            return E_FORBIDDEN;
        }
        if (!isfinite(x) || (v->kind == K_P && x < 0.0)
            || (v->kind == K_F && (TCPM_ISOMETRIC ? x <= 0.0 : x < 0.0))
            || (v->kind == K_TAMB && !(TCPM_T_MIN <= x && x <= TCPM_T_MAX))) {
            char b[32];
            snprintf(msg, n, "%s: input %s = %s is %s; allowed: %s", fn, v->name, repr(x, b),
                     isfinite(x) ? "out of range" : "not finite", v->range);
            return E_VALUE;
        }
        return 0;
    case K_T:
    case K_TS:
        if (!rights.state) {
            snprintf(msg, n, "%s: %s (continuous state, initial exact) cannot be set after "
                     "initialisation (requested %.17g K); set the continuous state with "
                     "SetContinuousStates", fn, v->name, x);
            return E_FORBIDDEN;
        }
        if (!(isfinite(x) && TCPM_T_MIN <= x && x <= TCPM_T_MAX)) {
            char b[32];
            snprintf(msg, n, "%s: start value %s = %s K is out of range; allowed: %s", fn,
                     v->name, repr(x, b), v->range);
            return E_VALUE;
        }
        return 0;
    case K_PARAM:
    case K_FIXED: return check_param(c, v, x, NULL, rights, fn, msg, n);
    case K_CONST:
        snprintf(msg, n, "%s: %s = %.17g is compiled into this native FMU (requested %.17g); "
                 "rebuild it with 'tcp-muscle build-fmu --backend native --params FILE' for "
                 "another muscle", fn, v->name, v->f64, x);
        return E_FORBIDDEN;
    default:
        snprintf(msg, n, "%s: %s (value reference %u) is not settable", fn, v->name, vr);
        return E_FORBIDDEN;
    }
}

void core_set_real(tcpm_core *c, unsigned vr, double x) {
    const tcpm_var *v = &TCPM_VARS[vr];
    tcpm_model *m = &c->m;
    switch (v->kind) {
    case K_P: m->P = x; break;
    case K_TAMB: m->Tamb = x; break;
    case K_F:
        if (x != m->F) m->eq_valid = 0;
        m->F = x;
        break;
    case K_T:
        if (x != m->T) m->eq_valid = 0;
        m->T = x;
        break;
    case K_TS: m->Ts = x; break;
    case K_PARAM:
    case K_FIXED: tcpm_set_param(m, v->idx, x, NULL); break;
    default: break;
    }
}

int core_state_finite(double x, const char *fn, char *msg, size_t n) {
    if (!isfinite(x)) {
        snprintf(msg, n, "%s: state T = %g K is not finite", fn, x);
        return E_VALUE;
    }
    return 0;
}

int core_get_int(tcpm_core *c, unsigned vr, int type, int *out, const char *fn, char *msg,
                 size_t n) {
    const tcpm_var *v = core_var(vr, type, fn, msg, n);
    if (!v) return E_VR;
    *out = v->kind == K_PARAM || v->kind == K_FIXED ? (int)tcpm_param(&c->m, v->idx) : v->i32;
    return 0;
}

int core_get_string(tcpm_core *c, unsigned vr, const char **out, const char *fn, char *msg,
                    size_t n) {
    const tcpm_var *v = core_var(vr, V_STR, fn, msg, n);
    if (!v) return E_VR;
    *out = v->kind == K_PARAM || v->kind == K_FIXED ? tcpm_param_string(&c->m, v->idx) : v->str;
    return 0;
}

int core_check_other(tcpm_core *c, unsigned vr, int type, int x, const char *s,
                     tcpm_set_rights rights, const char *fn, char *msg, size_t n) {
    const tcpm_var *v = core_var(vr, type, fn, msg, n);
    if (!v) return E_VR;
    if (v->kind == K_PARAM || v->kind == K_FIXED) {
        if (type == V_STR && !s) {
            snprintf(msg, n, "%s: the value of '%s' is NULL", fn, v->name);
            return E_VALUE;
        }
        return check_param(c, v, type == V_BOOL ? (x != 0) : (double)x, s, rights, fn, msg, n);
    }
    snprintf(msg, n, "%s: %s is compiled into this native FMU; rebuild it with 'tcp-muscle "
             "build-fmu --backend native --params FILE' for another muscle", fn, v->name);
    return E_FORBIDDEN;
}

void core_set_other(tcpm_core *c, unsigned vr, int x, const char *s) {
    const tcpm_var *v = &TCPM_VARS[vr];
    if (v->kind == K_PARAM || v->kind == K_FIXED)
        tcpm_set_param(&c->m, v->idx, v->type == V_BOOL ? (x != 0) : (double)x, s);
}

/* the column J_* of a known's kind (K_F acts through the contraction only: -1) */
static int known_column(int kind) {
    switch (kind) {
    case K_T: return J_T;
    case K_TS: return J_TS;
    case K_P: return J_U;
    case K_TAMB: return J_TAMB;
    default: return -1;
    }
}

int core_partial(tcpm_core *c, unsigned unknown, unsigned known, double *d, const char *fn,
                 char *msg, size_t n) {
    const tcpm_var *u = core_var(unknown, V_F64, fn, msg, n);
    if (!u) return E_VR;
    const tcpm_var *k = core_var(known, V_F64, fn, msg, n);
    if (!k) return E_VR;
    if (!(k->kind == K_T || k->kind == K_TS || k->kind == K_P || k->kind == K_F
          || k->kind == K_TAMB)) {
        snprintf(msg, n, "%s: known %s is not an input or a continuous state", fn, k->name);
        return E_VR;
    }
    tcpm_model *m = &c->m;
    tcpm_heat h;
    double dc[2];
    const double *row;
    int e;
    *d = 0.0;
    switch (u->kind) {
    case K_T: *d = k->kind == K_T ? 1.0 : 0.0; return 0;
    case K_TS: *d = k->kind == K_TS ? 1.0 : 0.0; return 0;
    case K_DER:
    case K_DER_TS:
    case K_LOSS:
    case K_ELEC:
        e = heat(c, 1, &h, dc, fn, msg, n);
        if (e) return e;
        row = u->kind == K_DER ? h.d_der[0] : u->kind == K_DER_TS ? h.d_der[1]
            : u->kind == K_LOSS ? h.d_loss : h.d_e[u->idx];
        /* the contraction c(T, F) of the resistance: d/dT and d/dF through dc */
        if (k->kind == K_F) *d = row[J_C] * dc[1];
        else *d = row[known_column(k->kind)] + (k->kind == K_T ? row[J_C] * dc[0] : 0.0);
        return 0;
    case K_OUT:
        if (k->kind != K_T && k->kind != K_F) return 0;
        e = tcpm_sensitivities(m, msg, n);
        if (e) return e;
        *d = k->kind == K_T ? m->dy_dT[u->idx] : m->dy_dF[u->idx];
        return 0;
    default:
        snprintf(msg, n, "%s: unknown %s is not an output, a state or a derivative", fn, u->name);
        return E_VR;
    }
}

/* ------------------------------------------------------------------ limits of the range */

/* how close to a limit [K] an event is taken as reaching it: the integrator locates the
 * crossing to far better than this */
#define Z_TOL 1e-6

void core_event_indicators(tcpm_core *c, double z[TCPM_NZ]) {
    char msg[TCPM_MSG];
    z[0] = c->m.T - TCPM_T_MIN;
    z[1] = TCPM_T_MAX - c->m.T;
    /* a sign, not a distance: the integrator brackets its change (the equilibrium's own
     * margins are not defined beyond the limit) */
    z[2] = z[0] > 0.0 && z[1] > 0.0 && tcpm_solve(&c->m, msg, sizeof msg) == TCPM_OK ? 1.0
                                                                                    : -1.0;
}

int core_limit_reached(tcpm_core *c, const char *fn, char *msg, size_t n) {
    double z[TCPM_NZ];
    core_event_indicators(c, z);
    for (int i = 0; i < 2; i++)
        if (!(z[i] > Z_TOL)) {
            snprintf(msg, n, "%s: T = %.17g K reached the %s limit %s = %g K of the model's "
                     "range (validity of the Table 1 CTE law) at t = %.17g s; the simulation "
                     "ends", fn, c->m.T, i ? "upper" : "lower", i ? "T_max" : "T_min",
                     i ? TCPM_T_MAX : TCPM_T_MIN, c->time);
            return TCPM_RANGE;
        }
    if (z[2] < 0.0) {
        char inner[TCPM_MSG];
        int e = tcpm_solve(&c->m, inner, sizeof inner);
        snprintf(msg, n, "%s: at t = %.17g s the coil equilibrium left the model's range: %s; "
                 "the simulation ends", fn, c->time, inner);
        return e ? e : TCPM_ERROR;
    }
    return 0;
}

int core_check_start(const tcpm_core *c, const char *fn, char *msg, size_t n) {
    double x[2];
    core_get_states(c, x);
    for (int i = 0; i < TCPM_NX; i++)
        if (!(isfinite(x[i]) && TCPM_T_MIN <= x[i] && x[i] <= TCPM_T_MAX)) {
            snprintf(msg, n, "%s: start value %s = %.17g K is out of range; allowed: [%g, %g] K "
                     "(validity of the Table 1 CTE law)", fn, i ? "T_surface" : "T", x[i],
                     TCPM_T_MIN, TCPM_T_MAX);
            return E_VALUE;
        }
    return 0;
}

#define BAD(...) do { snprintf(msg, n, __VA_ARGS__); return E_VALUE; } while (0)

/* the FMI layer's part of a state: time, the state T and the inputs in range */
static int check_layer_values(const tcpm_core *c, const char *fn, char *msg, size_t n) {
    const tcpm_model *m = &c->m;
    if (!isfinite(c->time)) BAD("%s: the state's time %g is not finite", fn, c->time);
    if (!(isfinite(m->T) && m->T > 0.0))
        BAD("%s: the state's T = %g K is not a finite absolute temperature", fn, m->T);
    if (!(isfinite(m->P) && m->P >= 0.0))
        BAD("%s: the state's input %s = %g %s is out of range; allowed: [0, inf) %s", fn,
            TCPM_HEAT_NAME, m->P, TCPM_HEAT_UNIT, TCPM_HEAT_UNIT);
    if (TCPM_NX > 1 && !(isfinite(m->Ts) && m->Ts > 0.0))
        BAD("%s: the state's T_surface = %g K is not a finite absolute temperature", fn, m->Ts);
    if (!(isfinite(m->F) && (TCPM_ISOMETRIC ? m->F > 0.0 : m->F >= 0.0)))
        BAD("%s: the state's mechanical input = %g is out of range; allowed: %s", fn, m->F,
            TCPM_ISOMETRIC ? "(0, inf) m" : "[0, inf) N");
    if (!(isfinite(m->Tamb) && TCPM_T_MIN <= m->Tamb && m->Tamb <= TCPM_T_MAX))
        BAD("%s: the state's input T_amb = %g K is out of range; allowed: [%g, %g] K", fn,
            m->Tamb, TCPM_T_MIN, TCPM_T_MAX);
    return 0;
}

int core_check_state(tcpm_core *self, const tcpm_core *state, const char *fn, char *msg,
                     size_t n) {
    int e = check_layer_values(state, fn, msg, n);
    if (e) return e;
    char inner[TCPM_MSG];
    if (tcpm_check_state(&self->m, &state->m, inner, sizeof inner))
        BAD("%s: in the state: %s", fn, inner);
    return 0;
}
