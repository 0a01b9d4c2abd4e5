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

#if TCPM_ISOMETRIC
static int solve_isometric(tcpm_model *m, char *msg, size_t n);
static int sens_isometric(tcpm_model *m, char *msg, size_t n);
#endif

int tcpm_solve(tcpm_model *m, char *msg, size_t n) {
    if (m->eq_valid) return TCPM_OK;
#if TCPM_ISOMETRIC
    return solve_isometric(m, msg, n);
#endif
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
#if TCPM_ISOMETRIC
    return sens_isometric(m, msg, n);
#endif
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

/* the values of a tcpm_heat (without the partials) */
static void heat_values(tcpm_heat *dst, const tcpm_heat *src) {
    dst->der[0] = src->der[0];
    dst->der[1] = src->der[1];
    dst->loss = src->loss;
    memcpy(dst->e, src->e, sizeof dst->e);
}

/* The FMI layer passes a const model to the thermal calls; the thermal cache is written
 * through a cast (it never changes a result: the key holds every input). Without partials
 * only the values of h are written. */
void tcpm_thermal(const tcpm_model *cm, double c, int partials, tcpm_heat *h) {
    tcpm_model *m = (tcpm_model *)cm;
    double key[12] = {m->T, m->Ts, m->P, m->Tamb, c, m->th[0], m->th[1], m->th[2], m->th[3],
                      m->el[0], m->el[1], m->el[2]};
    if (m->hc_valid && (m->hc_partials || !partials)
        && memcmp(key, m->hc_key, sizeof key) == 0) {
        if (partials) *h = m->hc;
        else heat_values(h, &m->hc);
        return;
    }
    tcpm_heat *o = &m->hc;
    double x[2] = {m->T, m->Ts}, v[3 + N_E], dv[(3 + N_E) * N_J];
    const double *arg[TCPM_SZ_ARG] = {x, &m->P, &m->Tamb, &c, m->th, m->el};
    double *res[TCPM_SZ_RES] = {v, dv};
    /* the derivative calls take gen_rhs, without the partials */
    call(partials ? gen_heat : gen_rhs, arg, res);
    if (partials) {
        memcpy(o->d_der, dv, sizeof o->d_der);
        memcpy(o->d_loss, dv + 2 * N_J, sizeof o->d_loss);
        memcpy(o->d_e, dv + 3 * N_J, sizeof o->d_e);
    }
    o->der[0] = v[0];
    o->der[1] = v[1];
    o->loss = v[2];
    memcpy(o->e, v + 3, sizeof o->e);
    memcpy(m->hc_key, key, sizeof key);
    m->hc_partials = partials;
    m->hc_valid = 1;
    if (partials) *h = *o;
    else heat_values(h, o);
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

void tcpm_restore(tcpm_model *dst, const tcpm_model *src) {
    *dst = *src;
    dst->hc_valid = 0;   /* a restored state's thermal cache is recomputed, never trusted */
}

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
    int flags[6] = {m->eq_valid, m->have_x, m->sens_valid, m->ref_valid, m->hc_valid,
                    m->hc_partials};
    for (int i = 0; i < 6; i++)
        if (flags[i] != 0 && flags[i] != 1) {
            snprintf(msg, n, "the equilibrium cache flags are corrupt");
            return TCPM_RANGE;
        }
    if (m->n_solves < 0) {
        snprintf(msg, n, "the solve counter is negative");
        return TCPM_RANGE;
    }
    if (m->ref_have != 0 && m->ref_have != 1) {
        snprintf(msg, n, "the equilibrium cache flags are corrupt");
        return TCPM_RANGE;
    }
    const double *cache[] = {m->x, &m->x_T, &m->x_F, m->dx_dT, m->dx_dF, m->d2x_dT2, m->y,
                             m->dy_dT, m->dy_dF, &m->ref_F, &m->ref_L, &m->ref_dL_dF,
                             &m->force, &m->dforce_dT, &m->dforce_dL, m->ref_x, m->ref_dx_dF};
    const int len[] = {3, 1, 1, 3, 3, 3, N_Y, N_Y, N_Y, 1, 1, 1, 1, 1, 1, 3, 3};
    for (int i = 0; i < 17; i++)
        if (!finite_all(cache[i], len[i])) {
            snprintf(msg, n, "the equilibrium cache holds a non-finite value");
            return TCPM_RANGE;
        }
    return TCPM_OK;
}

/* ------------------------------------------------------------------ the isometric variant
 * coil.coil_isometric: the length L = m->F [m] is prescribed and the force an unknown,
 * z = (eps_r, theta_c, R_c, F); the library's Newton, its checks and error classes, and the
 * warm start with its fallback to the cold start of the FMU's Python core. */
#if TCPM_ISOMETRIC

/* Python's max over four values (see pymax3) */
static double pymax4(const double r[4]) {
    double m = pymax3(fabs(r[0]), fabs(r[1]), fabs(r[2]));
    if (fabs(r[3]) > m) m = fabs(r[3]);
    return m;
}

/* M dx = r (M row-major, 4x4) by Gaussian elimination with partial pivoting, as LAPACK's
 * dgesv behind numpy.linalg.solve; nonzero for an exactly singular M (numpy's LinAlgError) */
static int solve4(const double M[16], const double r[4], double dx[4]) {
    double a[4][5];
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) a[i][j] = M[4 * i + j];
        a[i][4] = r[i];
    }
    for (int k = 0; k < 4; k++) {
        int p = k;
        for (int i = k + 1; i < 4; i++)
            if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0.0) return 1;
        if (p != k)
            for (int j = 0; j < 5; j++) {
                double t = a[k][j];
                a[k][j] = a[p][j];
                a[p][j] = t;
            }
        for (int i = k + 1; i < 4; i++) {
            double f = a[i][k] / a[k][k];
            for (int j = k; j < 5; j++) a[i][j] -= f * a[k][j];
        }
    }
    for (int i = 3; i >= 0; i--) {
        double s = a[i][4];
        for (int j = i + 1; j < 4; j++) s -= a[i][j] * dx[j];
        dx[i] = s / a[i][i];
    }
    return 0;
}

/* the Newton iteration of coil_isometric from z (in: start, out: last iterate): a full step,
 * halved only to keep the angle inside (0, pi/2) and the radius positive; returns the largest
 * scaled residual of the last evaluated iterate */
static double iso_newton(double T, double L, double z[4]) {
    double r[4], M[16], dx[4], res = INFINITY;
    for (int it = 0; it <= TCPM_MAX_ITER; it++) {
        const double *arg[TCPM_SZ_ARG] = {z, &T, &L};
        double *out[TCPM_SZ_RES] = {r, M};
        call(gen_iso_resjac, arg, out);
        res = pymax4(r);
        if (res <= TCPM_NEWTON_TOL) break;
        if (solve4(M, r, dx)) break;   /* singular: not converged */
        double lam = 1.0;
        while (lam > 1e-6 && !(0.0 < z[1] - lam * dx[1] && z[1] - lam * dx[1] < 0.5 * M_PI
                               && z[2] - lam * dx[2] > 0.0))
            lam *= 0.5;
        for (int i = 0; i < 4; i++) z[i] -= lam * dx[i];
    }
    return res;
}

/* gen_iso_full at a solution */
typedef struct { double r[4]; post_t q; double dz_dT[4], dz_dL[4]; } iso_full_t;

static void iso_full(const double z[4], double T, double L, iso_full_t *o) {
    const double *arg[TCPM_SZ_ARG] = {z, &T, &L};
    double *out[TCPM_SZ_RES] = {o->r, o->q.y, &o->q.surface, &o->q.contact, o->dz_dT, o->dz_dL};
    call(gen_iso_full, arg, out);
}

/* coil._reference_length at the force F [N]: L(T_ref, F), from the last reference state moved
 * along dx/dF, then from that state, then as the library (stress-free start, continuation) */
static int iso_reference(tcpm_model *m, double F, char *msg, size_t n) {
    if (m->ref_valid && m->ref_F == F) return TCPM_OK;
    double x[3], pred[3];
    int use_pred = 0;
    full_t fo;
    if (m->ref_have) {
        for (int i = 0; i < 3; i++) pred[i] = m->ref_x[i] + m->ref_dx_dF[i] * (F - m->ref_F);
        use_pred = -1.0 < pred[0] && pred[0] < 1.0 && 0.0 < pred[1] && pred[1] < 0.5 * M_PI
                   && 0.0 < pred[2] && pred[2] < TCPM_R_RUNAWAY * TCPM_LENGTH_ROPE;
    }
    double res = solve_isotonic(TCPM_T_REF, F, use_pred ? pred : NULL,
                                m->ref_have ? m->ref_x : NULL, x, &fo);
    if (res > TCPM_RESIDUAL_GUARANTEE)
        return reference_failure(classify_failure(m, TCPM_T_REF, F, x, res, msg, n), msg, n);
    if (!fo.valid) full(x, TCPM_T_REF, F, &fo);
    int e = check_state(m, TCPM_T_REF, F, x, &fo.q, 0, msg, n);
    if (e) return reference_failure(e, msg, n);
    m->ref_F = F;
    m->ref_L = fo.q.y[0];
    memcpy(m->ref_x, x, sizeof x);
    memcpy(m->ref_dx_dF, fo.dx_dF, sizeof x);
    m->ref_have = 1;
    m->ref_valid = 1;
    return TCPM_OK;
}

/* coil_isometric from the start z (out: the solution): the solve, the checks of
 * coil._check_state for a prescribed length, the stable stiffness, the reference length */
static int iso_attempt(tcpm_model *m, double T, double L, double z[4], iso_full_t *o,
                       char *msg, size_t n) {
    double res = iso_newton(T, L, z);
    if (!(res <= TCPM_RESIDUAL_GUARANTEE)) {
        snprintf(msg, n, "isometric coil equilibrium did not converge at temperature = %.6g K, "
                 "length = %.6g m: residual %.3g", T, L, res);
        return TCPM_CONVERGENCE;
    }
    iso_full(z, T, L, o);
    double F = z[3];
    char what[160];   /* written only on an error: formatting costs more than the solve */
#define WHAT snprintf(what, sizeof what, "temperature = %.6g K, length = %.6g m (force %.6g N)", \
                      T, L, F)
    if (z[2] <= TCPM_ENVELOPE_RADIUS) {
        WHAT;
        snprintf(msg, n, "%s: the coil is pulled straight (coil radius %.4g m is not above the "
                 "rope radius %.4g m: the rope would cross the coil axis); the muscle cannot "
                 "carry this load", what, z[2], TCPM_ENVELOPE_RADIUS);
        return TCPM_OVERLOAD;
    }
    if (o->q.surface > m->strain_limit) {
        WHAT;
        snprintf(msg, n, "%s: rope surface strain %.4g exceeds strain_limit %g; the muscle "
                 "cannot carry this load", what, o->q.surface, m->strain_limit);
        return TCPM_OVERLOAD;
    }
    if (o->q.contact < 0.0) {
        WHAT;
        snprintf(msg, n, "%s: adjacent coil turns touch (coil angle %.4g deg < contact angle "
                 "%.4g deg)", what, z[1] * 180.0 / M_PI,
                 atan(TCPM_ENVELOPE_RADIUS / (M_PI * z[2])) * 180.0 / M_PI);
        return TCPM_CONTACT;
    }
    double k = o->q.y[1];
    if (!(isfinite(k) && k > 0.0)) {
        WHAT;
        snprintf(msg, n, "%s: the solve did not converge to a stable equilibrium (tangent "
                 "stiffness dF/dL = %.4g N/m)", what, k);
        return TCPM_CONVERGENCE;
    }
#undef WHAT
    return F >= 0.0 ? iso_reference(m, F, msg, n) : TCPM_OK;
}

static int solve_isometric(tcpm_model *m, char *msg, size_t n) {
    double T = m->T, L = m->F;
    if (!(isfinite(T) && TCPM_T_MIN <= T && T <= TCPM_T_MAX)) {
        snprintf(msg, n, "temperature = %.17g K is out of range; allowed: [%g, %g] K (validity of "
                 "the Table 1 CTE law)", T, TCPM_T_MIN, TCPM_T_MAX);
        return TCPM_RANGE;
    }
    if (!(isfinite(L) && L > 0.0)) {
        snprintf(msg, n, "length = %.17g m is out of range; allowed: (0, inf) m", L);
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
    if (L >= TCPM_LENGTH_ROPE) {
        snprintf(msg, n, "temperature = %.6g K, length = %.6g m: the length is not below the "
                 "rope length %.6g m; the coil cannot be stretched straight", T, L,
                 TCPM_LENGTH_ROPE);
        return TCPM_OVERLOAD;
    }
    /* the starts: the last solution moved along dz/dT, dz/dL (at fixed length); the last
     * solution (the Python core's warm start); the library's cold start. A start that does
     * not converge (ConvergenceError) hands over to the next. */
    double starts[3][4];
    int have[3] = {0, m->have_x, 1};
    double dT = T - m->x_T, dL = L - m->x_F;
    if (m->have_x && (dT != 0.0 || dL != 0.0)) {
        for (int i = 0; i < 3; i++) starts[0][i] = m->x[i] + m->dx_dT[i] * dT + m->dx_dF[i] * dL;
        starts[0][3] = m->force + m->dforce_dT * dT + m->dforce_dL * dL;
        double *p = starts[0];
        have[0] = -1.0 < p[0] && p[0] < 1.0 && 0.0 < p[1] && p[1] < 0.5 * M_PI && 0.0 < p[2]
                  && p[2] < TCPM_R_RUNAWAY * TCPM_LENGTH_ROPE && isfinite(p[3]);
    }
    if (m->have_x) {
        memcpy(starts[1], m->x, 3 * sizeof(double));
        starts[1][3] = m->force;
    }
    starts[2][0] = 0.0;
    starts[2][1] = asin(L / TCPM_LENGTH_ROPE < 0.999 ? L / TCPM_LENGTH_ROPE : 0.999);
    starts[2][2] = TCPM_COIL_RADIUS;
    starts[2][3] = 0.0;
    double z[4];
    iso_full_t o;
    int e = TCPM_CONVERGENCE;
    for (int s = 0; s < 3 && e == TCPM_CONVERGENCE; s++) {
        if (!have[s]) continue;
        memcpy(z, starts[s], sizeof z);
        e = iso_attempt(m, T, L, z, &o, msg, n);
    }
    if (e) return e;
    double F = z[3], Lr = m->ref_L;
    double y[N_Y] = {L, (TCPM_L0 - L) / TCPM_L0, F >= 0.0 ? (Lr - L) / Lr : 0.0, o.q.y[1],
                     o.q.y[2], o.q.y[3], o.q.y[4], F};
    static const char *const names[N_Y] = {"length", "contraction", "actuation_strain",
                                           "stiffness", "recovery_torque", "bending_moment",
                                           "end_torque", "force"};
    for (int i = 0; i < N_Y; i++)
        if (!isfinite(y[i])) {
            snprintf(msg, n, "coil equilibrium gave a non-finite %s = %g at T = %.6g K", names[i],
                     y[i], T);
            return TCPM_CONVERGENCE;
        }
    memcpy(m->y, y, sizeof y);
    memcpy(m->x, z, sizeof m->x);
    m->force = F;
    memcpy(m->dx_dT, o.dz_dT, sizeof m->dx_dT);
    memcpy(m->dx_dF, o.dz_dL, sizeof m->dx_dF);
    m->dforce_dT = o.dz_dT[3];
    m->dforce_dL = o.dz_dL[3];
    memset(m->d2x_dT2, 0, sizeof m->d2x_dT2);
    m->x_T = T;
    m->x_F = L;
    m->have_x = 1;
    m->eq_valid = 1;
    m->sens_valid = 0;
    m->n_solves++;
    return TCPM_OK;
}

/* the outputs' derivatives at fixed length (dy_dT) and with respect to it (dy_dF): the length
 * and contraction follow L alone, the force F(T, L), the rest through x(T, F(T, L)) */
static int sens_isometric(tcpm_model *m, char *msg, size_t n) {
    double z[4] = {m->x[0], m->x[1], m->x[2], m->force}, dT[5], dL[5];
    double T = m->T, L = m->F;
    const double *arg[TCPM_SZ_ARG] = {z, &T, &L};
    double *out[TCPM_SZ_RES] = {dT, dL};
    call(gen_iso_sens, arg, out);
    double dLr = 0.0;
    if (m->force >= 0.0) {
        double a[5], b[5];
        sens(m->ref_x, TCPM_T_REF, m->ref_F, a, b);
        dLr = b[0];   /* dL(T_ref, F)/dF [m/N] */
    }
    for (int i = 1; i < 5; i++) {
        if (!(isfinite(dT[i]) && isfinite(dL[i]) && isfinite(dLr))) {
            snprintf(msg, n, "coil equilibrium gave a non-finite derivative (index %d) at T = "
                     "%.6g K, length = %.6g m", i, T, L);
            return TCPM_CONVERGENCE;
        }
    }
    m->dy_dT[Y_LENGTH] = 0.0;
    m->dy_dF[Y_LENGTH] = 1.0;
    m->dy_dT[Y_CONTRACTION] = 0.0;
    m->dy_dF[Y_CONTRACTION] = -1.0 / TCPM_L0;
    for (int i = 1; i < 5; i++) {
        m->dy_dT[Y_STIFFNESS + i - 1] = dT[i];
        m->dy_dF[Y_STIFFNESS + i - 1] = dL[i];
    }
    m->dy_dT[Y_FORCE] = m->dforce_dT;
    m->dy_dF[Y_FORCE] = m->dforce_dL;
    if (m->force >= 0.0) {   /* (L_ref(F) - L) / L_ref(F) */
        double Lr = m->ref_L, da_dF = L * dLr / (Lr * Lr);
        m->dy_dT[Y_ACTUATION] = da_dF * m->dforce_dT;
        m->dy_dF[Y_ACTUATION] = -1.0 / Lr + da_dF * m->dforce_dL;
    } else {
        m->dy_dT[Y_ACTUATION] = m->dy_dF[Y_ACTUATION] = 0.0;
    }
    m->sens_valid = 1;
    return TCPM_OK;
}
#endif
