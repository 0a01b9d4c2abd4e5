/* tcp-muscle native backend: solver logic of tcp_muscle.model.coil over the generated
 * formulas. See tcpm_model.h. */
#include "tcpm_model.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "tcpm_config.h"
#include "tcpm_gen.h"
#include "tcpm_sizes.h"

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static void call(gen_fn f, const double **arg, double **res) {
    casadi_int iw[TCPM_SZ_IW];
    double w[TCPM_SZ_W];
    f(arg, res, iw, w, 0);
}

/* Python's max(a, b, c): keeps the first, replaced only by a strictly larger value */
static double pymax3(double a, double b, double c) {
    double m = a;
    if (b > m) m = b;
    if (c > m) m = c;
    return m;
}

static double resid(const double x[3], double T, double F, double r[3], double dx[3]) {
    const double *arg[TCPM_SZ_ARG] = {x, &T, &F};
    if (dx) {
        double *res[TCPM_SZ_RES] = {r, dx};
        call(gen_resjac, arg, res);
    } else {
        double *res[TCPM_SZ_RES] = {r};
        call(gen_res, arg, res);
    }
    return pymax3(fabs(r[0]), fabs(r[1]), fabs(r[2]));
}

void tcpm_init(tcpm_model *m) {
    memset(m, 0, sizeof *m);
    m->T = TCPM_START_T;
    m->Tamb = TCPM_START_TAMB;
    m->P = TCPM_START_P;
    m->F = TCPM_START_F;
    m->th[0] = TCPM_DENSITY;
    m->th[1] = TCPM_SPECIFIC_HEAT;
    m->th[2] = TCPM_H_CONV;
    m->th[3] = TCPM_SURFACE_FACTOR;
    m->strain_limit = TCPM_STRAIN_LIMIT;
    const double el[3] = TCPM_EL_START;
    memcpy(m->el, el, sizeof m->el);
    m->Ts = TCPM_START_TS;
}

typedef struct { double y[5], surface, contact; } post_t;

/* one gen_full evaluation: residual, dx/dT, dx/dF and the outputs at x */
typedef struct { double r[3], dx_dT[3], dx_dF[3]; post_t q; int valid; } full_t;

static double full(const double x[3], double T, double F, full_t *o) {
    const double *arg[TCPM_SZ_ARG] = {x, &T, &F};
    double *res[TCPM_SZ_RES] = {o->r, o->dx_dT, o->dx_dF, o->q.y, &o->q.surface, &o->q.contact};
    call(gen_full, arg, res);
    o->valid = 1;
    return pymax3(fabs(o->r[0]), fabs(o->r[1]), fabs(o->r[2]));
}

/* damped Newton from x (in: start, out: last iterate); returns the largest scaled residual
 * (coil._newton). With fo, every iterate after the start is evaluated by gen_full (it is
 * usually the solution; its Newton step is evaluated only if it is not) and fo->valid says
 * that fo belongs to the returned x. */
static double newton(double T, double F, double x[3], full_t *fo) {
    const double half_pi = 0.5 * M_PI;
    double eps = x[0], th = x[1], R = x[2];
    double r[3], dx[3], xn[3], rn[3], dxn[3];
    double res = resid(x, T, F, r, dx);
    if (fo) fo->valid = 0;
    for (int it = 0; it < TCPM_MAX_ITER; it++) {
        if (res <= TCPM_NEWTON_TOL) break;
        if (!isfinite(dx[0] + dx[1] + dx[2])) break;   /* singular Jacobian */
        double lam = 1.0, res_n = INFINITY;
        while (!(0.0 < th - lam * dx[1] && th - lam * dx[1] < half_pi && R - lam * dx[2] > 0.0)) {
            lam *= 0.5;   /* keep the angle inside (0, pi/2) and the radius positive */
            if (lam < 1e-9) break;
        }
        for (int k = 0; k < 30; k++) {   /* backtracking on the largest scaled residual */
            xn[0] = eps - lam * dx[0];
            xn[1] = th - lam * dx[1];
            xn[2] = R - lam * dx[2];
            if (!(-1.0 < xn[0] && xn[0] < 1.0 && xn[2] < TCPM_R_RUNAWAY * TCPM_LENGTH_ROPE)) {
                res_n = INFINITY;   /* left the model's domain (runaway) */
                break;
            }
            res_n = fo ? full(xn, T, F, fo) : resid(xn, T, F, rn, dxn);
            if (res_n < res || lam < 1e-6) break;
            lam *= 0.5;
        }
        if (!isfinite(res_n)) {
            if (fo) fo->valid = 0;
            break;
        }
        eps = xn[0]; th = xn[1]; R = xn[2];
        res = res_n;
        if (!fo) memcpy(dx, dxn, sizeof dx);
        else if (res > TCPM_NEWTON_TOL) resid(xn, T, F, rn, dx);   /* not converged: the step */
    }
    x[0] = eps; x[1] = th; x[2] = R;
    return res;
}

/* coil._solve_isotonic: warm start (from the predicted start pred, then from guess), then the
 * stress-free start, then continuation; fo (may be NULL) as in newton() */
static double solve_isotonic(double T, double F, const double *pred, const double *guess,
                             double x[3], full_t *fo) {
    const double x_ref[3] = {0.0, TCPM_COIL_ANGLE, TCPM_COIL_RADIUS};
    double res = INFINITY;
    if (pred) {
        memcpy(x, pred, sizeof x_ref);
        res = newton(T, F, x, fo);
    }
    if (res > TCPM_RESIDUAL_GUARANTEE) {
        memcpy(x, guess ? guess : x_ref, sizeof x_ref);
        res = newton(T, F, x, fo);
    }
    if (res > TCPM_RESIDUAL_GUARANTEE && guess) {
        memcpy(x, x_ref, sizeof x_ref);
        res = newton(T, F, x, fo);
    }
    if (res > TCPM_RESIDUAL_GUARANTEE) {
        memcpy(x, x_ref, sizeof x_ref);
        for (int k = 1; k <= 20; k++) {
            double f = k / 20.0;
            res = newton(TCPM_T_REF + f * (T - TCPM_T_REF), f * F, x, k == 20 ? fo : NULL);
            if (res > TCPM_RESIDUAL_GUARANTEE) break;
        }
    }
    if (fo && res > TCPM_RESIDUAL_GUARANTEE) fo->valid = 0;
    return res;
}

/* the predicted start of the solve at (T, F) from the last solution x:
 * x + (dx/dT + d2x/dT2 dT / 2) dT + dx/dF dF; used if it stays in the model's domain */
static int predict(const tcpm_model *m, double T, double F, double p[3]) {
    double dT = T - m->x_T, dF = F - m->x_F;
    if (!m->have_x || (dT == 0.0 && dF == 0.0)) return 0;
    for (int i = 0; i < 3; i++)
        p[i] = m->x[i] + (m->dx_dT[i] + m->d2x_dT2[i] * dT) * dT + m->dx_dF[i] * dF;
    return -1.0 < p[0] && p[0] < 1.0 && 0.0 < p[1] && p[1] < 0.5 * M_PI && 0.0 < p[2]
           && p[2] < TCPM_R_RUNAWAY * TCPM_LENGTH_ROPE;   /* false for NaN */
}

static int classify_failure(const tcpm_model *m, double T, double F, const double x[3],
                            double res, char *msg, size_t n) {
    int over = x[1] > 0.45 * M_PI || fabs(x[0]) > m->strain_limit;
    snprintf(msg, n, "coil equilibrium did not converge at temperature = %.6g K, load = %.6g N: "
             "scaled residual %.3g > %g%s", T, F, res, TCPM_RESIDUAL_GUARANTEE,
             over ? "; the coil is pulled straight (load beyond capacity)" : "");
    return over ? TCPM_OVERLOAD : TCPM_CONVERGENCE;
}

static void post(const double x[3], double T, double F, post_t *q) {
    const double *arg[TCPM_SZ_ARG] = {x, &T, &F};
    double *res[TCPM_SZ_RES] = {q->y, &q->surface, &q->contact};
    call(gen_post, arg, res);
}

static void sens(const double x[3], double T, double F, double dy_dT[5], double dy_dF[5]) {
    const double *arg[TCPM_SZ_ARG] = {x, &T, &F};
    double *res[TCPM_SZ_RES] = {dy_dT, dy_dF};
    call(gen_sens, arg, res);
}

/* coil._check_state: the coil pulled straight, the strain limit, coil contact */
static int check_state(const tcpm_model *m, double T, double F, const double x[3],
                       const post_t *q, int strain, char *msg, size_t n) {
    double L = q->y[0];
    if (L >= TCPM_LENGTH_ROPE) {
        snprintf(msg, n, "temperature = %.6g K, load = %.6g N: the coil is pulled straight "
                 "(length %.6g m reaches the rope length %.6g m, rope strain %.3g); the muscle "
                 "cannot carry this load", T, F, L, TCPM_LENGTH_ROPE, x[0]);
        return TCPM_OVERLOAD;
    }
    if (x[2] <= TCPM_ENVELOPE_RADIUS) {
        snprintf(msg, n, "temperature = %.6g K, load = %.6g N: the coil is pulled straight (coil "
                 "radius %.4g m is not above the rope radius %.4g m: the rope would cross the "
                 "coil axis); the muscle cannot carry this load", T, F, x[2],
                 TCPM_ENVELOPE_RADIUS);
        return TCPM_OVERLOAD;
    }
    if (strain && q->surface > m->strain_limit) {
        snprintf(msg, n, "temperature = %.6g K, load = %.6g N: rope surface strain %.4g exceeds "
                 "strain_limit %g; the muscle cannot carry this load", T, F, q->surface,
                 m->strain_limit);
        return TCPM_OVERLOAD;
    }
    if (q->contact < 0.0) {
        snprintf(msg, n, "temperature = %.6g K, load = %.6g N: adjacent coil turns touch (coil "
                 "angle %.4g deg < contact angle %.4g deg)", T, F, x[1] * 180.0 / M_PI,
                 atan(TCPM_ENVELOPE_RADIUS / (M_PI * x[2])) * 180.0 / M_PI);
        return TCPM_CONTACT;
    }
    return TCPM_OK;
}

/* a failure of the reference state says so (not the state asked for), as the library does */
static int reference_failure(int e, char *msg, size_t n) {
    char tmp[1024];
    snprintf(tmp, sizeof tmp, "%s", msg);
    snprintf(msg, n, "reference state of the actuation strain (T_ref): %s", tmp);
    return e;
}

/* coil._reference_length: L(T_ref, F) and dL/dF there, from the stress-free start */
static int reference_length(tcpm_model *m, double F, char *msg, size_t n) {
    if (m->ref_valid && m->ref_F == F) return TCPM_OK;
    double x[3];
    post_t q;
    double res = solve_isotonic(TCPM_T_REF, F, NULL, NULL, x, NULL);
    if (res > TCPM_RESIDUAL_GUARANTEE)
        return reference_failure(classify_failure(m, TCPM_T_REF, F, x, res, msg, n), msg, n);
    post(x, TCPM_T_REF, F, &q);
    int e = check_state(m, TCPM_T_REF, F, x, &q, 0, msg, n);
    if (e) return reference_failure(e, msg, n);
    double dT[5], dF[5];
    sens(x, TCPM_T_REF, F, dT, dF);
    m->ref_F = F;
    m->ref_L = q.y[0];
    m->ref_dL_dF = dF[0];
    m->ref_valid = 1;
    return TCPM_OK;
}

double tcpm_thermal_strain(double T) {
    double worst;
    const double *arg[TCPM_SZ_ARG] = {&T};
    double *res[TCPM_SZ_RES] = {&worst};
    call(gen_thermal_strain, arg, res);
    return worst;
}

int tcpm_solve(tcpm_model *m, char *msg, size_t n) {
    if (m->eq_valid) return TCPM_OK;
    double T = m->T, F = m->F;
    if (!(isfinite(T) && TCPM_T_MIN <= T && T <= TCPM_T_MAX)) {
        snprintf(msg, n, "temperature = %.17g K is out of range; allowed: [%g, %g] K (validity of "
                 "the Table 1 CTE law)", T, TCPM_T_MIN, TCPM_T_MAX);
        return TCPM_RANGE;
    }
    if (!(isfinite(F) && F >= 0.0)) {
        snprintf(msg, n, "load = %.17g N is out of range; allowed: [0, inf) N (a hanging load "
                 "pulls)", F);
        return TCPM_RANGE;
    }
    double worst = tcpm_thermal_strain(T);
    if (!(worst <= TCPM_THERMAL_STRAIN_LIMIT)) {
        snprintf(msg, n, "temperature = %.17g K is out of range for these parameters: the rope's "
                 "free thermal strain %.3g exceeds %g (small-strain model); allowed: a "
                 "temperature closer to T_ref or smaller expansion coefficients", T, worst,
                 TCPM_THERMAL_STRAIN_LIMIT);
        return TCPM_RANGE;
    }
    double x[3], pred[3];
    full_t fo;
    double res = solve_isotonic(T, F, predict(m, T, F, pred) ? pred : NULL,
                                m->have_x ? m->x : NULL, x, &fo);
    if (res > TCPM_RESIDUAL_GUARANTEE) return classify_failure(m, T, F, x, res, msg, n);
    if (!fo.valid) full(x, T, F, &fo);   /* the start was already converged */
    const post_t *q = &fo.q;
    int e = check_state(m, T, F, x, q, 1, msg, n);
    if (e) return e;
    e = reference_length(m, F, msg, n);
    if (e) return e;
    double k = q->y[1];
    if (!(isfinite(k) && k > 0.0)) {
        snprintf(msg, n, "temperature = %.6g K, load = %.6g N: the solve did not converge to a "
                 "stable equilibrium (tangent stiffness dF/dL = %.4g N/m)", T, F, k);
        return TCPM_CONVERGENCE;
    }
    if (!isfinite(q->y[0] + q->y[1] + q->y[2] + q->y[3] + q->y[4])) {   /* NaN if one is not */
        int i = 0;
        while (i < 4 && isfinite(q->y[i])) i++;
        snprintf(msg, n, "coil equilibrium gave a non-finite output (index %d) at T = %.6g "
                 "K, load = %.6g N", i, T, F);
        return TCPM_CONVERGENCE;
    }
    double L = q->y[0], Lr = m->ref_L;
    m->y[Y_LENGTH] = L;
    m->y[Y_CONTRACTION] = (TCPM_L0 - L) / TCPM_L0;
    m->y[Y_ACTUATION] = (Lr - L) / Lr;
    m->y[Y_STIFFNESS] = k;
    m->y[Y_MT] = q->y[2];
    m->y[Y_MB] = q->y[3];
    m->y[Y_MC] = q->y[4];
    /* the second-order term from the last two dx/dT, at the same load and 1 mK apart at least
     * (closer, their difference is round-off) */
    int second = m->have_x && m->x_F == F && fabs(T - m->x_T) >= 1e-3;
    for (int i = 0; i < 3; i++)
        m->d2x_dT2[i] = second ? 0.5 * (fo.dx_dT[i] - m->dx_dT[i]) / (T - m->x_T) : 0.0;
    memcpy(m->x, x, sizeof x);
    memcpy(m->dx_dT, fo.dx_dT, sizeof x);
    memcpy(m->dx_dF, fo.dx_dF, sizeof x);
    m->x_T = T;
    m->x_F = F;
    m->have_x = 1;
    m->eq_valid = 1;
    m->sens_valid = 0;
    m->n_solves++;
    return TCPM_OK;
}

int tcpm_sensitivities(tcpm_model *m, char *msg, size_t n) {
    int e = tcpm_solve(m, msg, n);
    if (e || m->sens_valid) return e;
    double dT[5], dF[5], L = m->y[Y_LENGTH], Lr = m->ref_L;
    sens(m->x, m->T, m->F, dT, dF);
    for (int i = 0; i < 5; i++) {
        if (!(isfinite(dT[i]) && isfinite(dF[i]))) {
            snprintf(msg, n, "coil equilibrium gave a non-finite derivative (index %d) at T = "
                     "%.6g K, load = %.6g N", i, m->T, m->F);
            return TCPM_CONVERGENCE;
        }
    }
    m->dy_dT[Y_LENGTH] = dT[0];
    m->dy_dT[Y_CONTRACTION] = -dT[0] / TCPM_L0;
    m->dy_dT[Y_ACTUATION] = -dT[0] / Lr;
    m->dy_dF[Y_LENGTH] = dF[0];
    m->dy_dF[Y_CONTRACTION] = -dF[0] / TCPM_L0;
    m->dy_dF[Y_ACTUATION] = (m->ref_dL_dF * L - Lr * dF[0]) / (Lr * Lr);
    for (int i = 1; i < 5; i++) {
        m->dy_dT[Y_STIFFNESS + i - 1] = dT[i];
        m->dy_dF[Y_STIFFNESS + i - 1] = dF[i];
    }
    m->sens_valid = 1;
    return TCPM_OK;
}

int tcpm_needs_contraction(const tcpm_model *m) { return TCPM_DRIVE != 0 && m->el[2] != 0.0; }

void tcpm_thermal(const tcpm_model *m, double c, int partials, tcpm_heat *h) {
    double x[2] = {m->T, m->Ts}, v[3 + N_E], dv[(3 + N_E) * N_J];
    const double *arg[TCPM_SZ_ARG] = {x, &m->P, &m->Tamb, &c, m->th, m->el};
    double *res[TCPM_SZ_RES] = {v, dv};
    /* the derivative calls take gen_rhs, without the partials */
    call(partials ? gen_heat : gen_rhs, arg, res);
    h->der[0] = v[0];
    h->der[1] = v[1];
    h->loss = v[2];
    memcpy(h->e, v + 3, sizeof h->e);
    if (partials) {
        memcpy(h->d_der, dv, sizeof h->d_der);
        memcpy(h->d_loss, dv + 2 * N_J, sizeof h->d_loss);
        memcpy(h->d_e, dv + 3 * N_J, sizeof h->d_e);
    }
}

void tcpm_cs_step(const tcpm_model *m, double c, double dc_dT, double h, double x_next[2]) {
    double x[2] = {m->T, m->Ts};
    const double *arg[TCPM_SZ_ARG] = {x, &m->P, &m->Tamb, &c, &dc_dT, &h, m->th, m->el};
    double *res[TCPM_SZ_RES] = {x_next};
    call(gen_cs_step, arg, res);
}

static const char *const TH_NAMES[4] = {"density", "specific_heat", "h_conv", "surface_factor"};
static const double TH_LO[4] = TCPM_TH_LO, TH_HI[4] = TCPM_TH_HI;
static const char *const TH_RANGE[4] = TCPM_TH_RANGE;

int tcpm_check_thermal_param(int i, double v, char *msg, size_t n) {
    if (i < 0 || i > 3) return 1;
    if (!(isfinite(v) && v > TH_LO[i] && v < TH_HI[i])) {
        snprintf(msg, n, "parameter '%s' = %.17g is out of range; allowed: %s", TH_NAMES[i], v,
                 TH_RANGE[i]);
        return 1;
    }
    return 0;
}

int tcpm_check_strain_limit(double v, char *msg, size_t n) {
    if (!(isfinite(v) && v > 0.0 && v < 1.0)) {
        snprintf(msg, n, "parameter 'strain_limit' = %.17g is out of range; allowed: (0, 1) 1",
                 v);
        return 1;
    }
    return 0;
}

static const char *const EL_NAMES[3] = TCPM_EL_NAMES;
static const double EL_LO[3] = TCPM_EL_LO, EL_HI[3] = TCPM_EL_HI;
static const int EL_LO_OPEN[3] = TCPM_EL_LO_OPEN, EL_HI_OPEN[3] = TCPM_EL_HI_OPEN;
static const char *const EL_RANGE[3] = TCPM_EL_RANGE;

/* R_ref, alpha_R, R_contraction (i = 0..2) against the ranges of the parameter table */
static int check_electrical_param(int i, double v, char *msg, size_t n) {
    int ok = isfinite(v) && (EL_LO_OPEN[i] ? v > EL_LO[i] : v >= EL_LO[i])
             && (EL_HI_OPEN[i] ? v < EL_HI[i] : v <= EL_HI[i]);
    if (!ok) {
        snprintf(msg, n, "parameter '%s' = %.17g is out of range; allowed: %s", EL_NAMES[i], v,
                 EL_RANGE[i]);
        return 1;
    }
    return 0;
}

/* ------------------------------------------------ the rest of the FMI layer's core interface */

int tcpm_open(tcpm_model *m, const char *resources, char *msg, size_t n) {
    (void)m; (void)resources; (void)msg; (void)n;
    return 0;
}

void tcpm_close(tcpm_model *m) { (void)m; }

void tcpm_restore(tcpm_model *dst, const tcpm_model *src) { *dst = *src; }

int tcpm_check_all(tcpm_model *m, char *msg, size_t n) {
    (void)m; (void)msg; (void)n;
    return 0;
}

double tcpm_param(const tcpm_model *m, int i) {
    return i >= 0 && i < 4 ? m->th[i] : i >= 5 && i < 8 ? m->el[i - 5] : m->strain_limit;
}

const char *tcpm_param_string(const tcpm_model *m, int i) {
    (void)m; (void)i;
    return "";
}

int tcpm_check_param(tcpm_model *m, int i, double v, const char *s, int initialized, char *msg,
                     size_t n) {
    (void)m; (void)s; (void)initialized;
    return i >= 0 && i < 4   ? tcpm_check_thermal_param(i, v, msg, n)
           : i >= 5 && i < 8 ? check_electrical_param(i - 5, v, msg, n)
                             : tcpm_check_strain_limit(v, msg, n);
}

void tcpm_set_param(tcpm_model *m, int i, double v, const char *s) {
    (void)s;
    if (i >= 0 && i < 4) {
        m->th[i] = v;
        return;
    }
    if (i >= 5 && i < 8) {   /* the resistance: no effect on the equilibrium */
        m->el[i - 5] = v;
        return;
    }
    if (v != m->strain_limit) m->eq_valid = m->ref_valid = 0;
    m->strain_limit = v;
}

const char *tcpm_error(const tcpm_model *m) {
    (void)m;
    return NULL;
}

static int finite_all(const double *v, int k) {
    for (int i = 0; i < k; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

int tcpm_check_state(tcpm_model *self, const tcpm_model *m, char *msg, size_t n) {
    (void)self;
    for (int i = 0; i < 4; i++)
        if (tcpm_check_thermal_param(i, m->th[i], msg, n)) return TCPM_RANGE;
    if (tcpm_check_strain_limit(m->strain_limit, msg, n)) return TCPM_RANGE;
    for (int i = 0; i < 3; i++)
        if (check_electrical_param(i, m->el[i], msg, n)) return TCPM_RANGE;
    if (!isfinite(m->Ts)) {
        snprintf(msg, n, "the surface temperature T_surface = %g K is not finite", m->Ts);
        return TCPM_RANGE;
    }
    int flags[4] = {m->eq_valid, m->have_x, m->sens_valid, m->ref_valid};
    for (int i = 0; i < 4; i++)
        if (flags[i] != 0 && flags[i] != 1) {
            snprintf(msg, n, "the equilibrium cache flags are corrupt");
            return TCPM_RANGE;
        }
    if (m->n_solves < 0) {
        snprintf(msg, n, "the solve counter is negative");
        return TCPM_RANGE;
    }
    const double *cache[] = {m->x, &m->x_T, &m->x_F, m->dx_dT, m->dx_dF, m->d2x_dT2, m->y,
                             m->dy_dT, m->dy_dF, &m->ref_F, &m->ref_L, &m->ref_dL_dF};
    const int len[] = {3, 1, 1, 3, 3, 3, N_Y, N_Y, N_Y, 1, 1, 1};
    for (int i = 0; i < 12; i++)
        if (!finite_all(cache[i], len[i])) {
            snprintf(msg, n, "the equilibrium cache holds a non-finite value");
            return TCPM_RANGE;
        }
    return TCPM_OK;
}
