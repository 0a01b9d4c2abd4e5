/* tcp-muscle joint core: the variable access of the FMI layer (fmi/tcpm_core.h) for the pulley
 * joint of tcpm_model.h; the layer's tcpm_common.c does the value-reference lookup, the FMU
 * states and the checks of the experiment and of a step, cs_only_core.h what this core shares
 * with every Co-Simulation-only core.
 *
 * A Co-Simulation step of h [s] integrates (theta, omega) with the muscle lengths L_1, L_2
 * held at their values at the step's start, by the integrator the project's runtime uses for
 * the same joint (tcp_muscle.model.pulley.step: scipy's RK45, an explicit Runge-Kutta 5(4) of
 * Dormand and Prince with scipy's step-size control, relative tolerance JOINT_RTOL, absolute
 * JOINT_ATOL, the interval (0, h) started afresh at every communication step): the tableau,
 * the initial step selection and the acceptance rule are scipy's, step for step, so the FMU
 * gives the runtime's angle to rounding. The right-hand side and the tendon forces are C that
 * CasADi generates from the model's functions (joint_gen.c). The outputs F_1, F_2 are the
 * tendons' forces at the present angle and the present inputs (direct feedthrough). Any step
 * size is accepted; a step whose integration fails or leaves finite numbers is refused with
 * everything rolled back. No allocation after instantiation. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "joint_gen.h"
#include "joint_sizes.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#define CS_ONLY_FMU "the joint FMU"
#define CS_ONLY_ATTACHES_NOTHING 1
#define CS_ONLY_NP JOINT_NP
#define CS_ONLY_PARAM(table) JOINT_P_##table
#define CS_ONLY_HI_OPEN 1   /* the parameter table, its range check: cs_only_core.h */
#include "cs_only_core.h"

/* variable kinds of this core (tcpm_vars.h) */
enum { J_TIME, J_LENGTH, J_OUT, J_PARAM, J_CONST, J_IOUT };
/* the outputs (J_OUT idx) */
enum { O_THETA, O_OMEGA, O_F1, O_F2 };

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static void call(gen_fn f, const double *const *in, int n_in, double *const *out, int n_out) {
    casadi_int iw[JOINT_SZ_IW];
    double w[JOINT_SZ_W];
    const double *arg[JOINT_SZ_ARG];
    double *res[JOINT_SZ_RES];
    for (int i = 0; i < n_in; i++) arg[i] = in[i];
    for (int i = 0; i < n_out; i++) res[i] = out[i];
    f(arg, res, iw, w, 0);
}

/* d(theta, omega)/dt at x with the lengths L (pulley.derivative) */
static void rhs(const tcpm_model *m, const double x[2], double dx[2]) {
    const double *in[3] = {x, m->L, m->p};
    double *out[1] = {dx};
    call(joint_rhs, in, 3, out, 1);
}

/* the tendons' forces [N] at theta with the lengths L (pulley.tendon_forces) */
static void forces(const tcpm_model *m, double theta, double F[2]) {
    const double *in[3] = {&theta, m->L, m->p};
    double *out[1] = {F};
    call(joint_forces, in, 3, out, 1);
}

/* ---- scipy.integrate.RK45 over (0, h) */

#define RK_N_STAGES 6
static const double RK_C[RK_N_STAGES] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};
static const double RK_A[RK_N_STAGES][5] = {
    {0.0, 0.0, 0.0, 0.0, 0.0},
    {1.0 / 5, 0.0, 0.0, 0.0, 0.0},
    {3.0 / 40, 9.0 / 40, 0.0, 0.0, 0.0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0.0, 0.0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0.0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}};
static const double RK_B[RK_N_STAGES] = {35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192,
                                         -2187.0 / 6784, 11.0 / 84};
static const double RK_E[RK_N_STAGES + 1] = {-71.0 / 57600, 0.0, 71.0 / 16695, -71.0 / 1920,
                                             17253.0 / 339200, -22.0 / 525, 1.0 / 40};
#define RK_SAFETY 0.9
#define RK_MIN_FACTOR 0.2
#define RK_MAX_FACTOR 10.0
#define RK_ERROR_EXPONENT (-1.0 / 5)
/* a bound on the steps of one communication step: a step of the joint takes tens */
#define RK_MAX_STEPS 1000000

/* scipy's norm: the root mean square of the two components */
static double rms(double a, double b) { return sqrt(a * a + b * b) / sqrt(2.0); }

static double scale_of(double y) { return JOINT_ATOL + fabs(y) * JOINT_RTOL; }

/* select_initial_step(order 4) of scipy.integrate._ivp.common */
static double initial_step(const tcpm_model *m, const double y[2], const double f[2],
                           double interval) {
    double s0 = scale_of(y[0]), s1 = scale_of(y[1]);
    double d0 = rms(y[0] / s0, y[1] / s1), d1 = rms(f[0] / s0, f[1] / s1);
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (interval < h0) h0 = interval;
    double y1[2] = {y[0] + h0 * f[0], y[1] + h0 * f[1]}, f1[2];
    rhs(m, y1, f1);
    double d2 = rms((f1[0] - f[0]) / s0, (f1[1] - f[1]) / s1) / h0;
    double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3)
                                             : pow(0.01 / fmax(d1, d2), 1.0 / (4 + 1));
    double h = 100 * h0;
    if (h1 < h) h = h1;
    if (interval < h) h = interval;
    return h;
}

/* rk_step: y_new, f_new = K[6] and the stages K of a step of h from (t, y) */
static void rk_step(const tcpm_model *m, const double y[2], const double f[2], double h,
                    double K[RK_N_STAGES + 1][2], double y_new[2]) {
    K[0][0] = f[0];
    K[0][1] = f[1];
    for (int s = 1; s < RK_N_STAGES; s++) {
        double dy[2];
        for (int i = 0; i < 2; i++) {
            double acc = 0.0;
            for (int j = 0; j < s; j++) acc += K[j][i] * RK_A[s][j];
            dy[i] = acc * h;
        }
        double ys[2] = {y[0] + dy[0], y[1] + dy[1]};
        rhs(m, ys, K[s]);
    }
    for (int i = 0; i < 2; i++) {
        double acc = 0.0;
        for (int j = 0; j < RK_N_STAGES; j++) acc += K[j][i] * RK_B[j];
        y_new[i] = y[i] + h * acc;
    }
    rhs(m, y_new, K[RK_N_STAGES]);
}

/* the state after h [s] from m->x with m->L held; 0 or a code with the message */
static int integrate(tcpm_model *m, double h, char *msg, size_t n) {
    double t = 0.0, y[2] = {m->x[0], m->x[1]}, f[2];
    double K[RK_N_STAGES + 1][2];
    rhs(m, y, f);
    double h_abs = initial_step(m, y, f, h);
    int steps = 0;
    while (t < h) {   /* solve_ivp: until the solver's time reaches t_bound = h */
        if (++steps > RK_MAX_STEPS) {
            snprintf(msg, n, "the joint's integration took more than %d steps within one "
                     "communication step of %.17g s", RK_MAX_STEPS, h);
            return TCPM_CONVERGENCE;
        }
        double min_step = 10 * fabs(nextafter(t, INFINITY) - t);
        if (h_abs < min_step) h_abs = min_step;
        int accepted = 0, rejected = 0;
        double t_new = t, y_new[2];
        while (!accepted) {
            if (h_abs < min_step) {
                snprintf(msg, n, "the joint's integration step fell below %g s at %.17g s "
                         "into the communication step (the state or inputs are not finite?)",
                         min_step, t);
                return TCPM_CONVERGENCE;
            }
            t_new = t + h_abs;
            if (t_new - h > 0) t_new = h;
            double hs = t_new - t;
            h_abs = fabs(hs);
            rk_step(m, y, f, hs, K, y_new);
            double e[2];
            for (int i = 0; i < 2; i++) {
                double acc = 0.0;
                for (int j = 0; j < RK_N_STAGES + 1; j++) acc += K[j][i] * RK_E[j];
                double sc = JOINT_ATOL + fmax(fabs(y[i]), fabs(y_new[i])) * JOINT_RTOL;
                e[i] = acc * hs / sc;
            }
            double err = rms(e[0], e[1]);
            if (err < 1) {
                double factor = err == 0 ? RK_MAX_FACTOR
                                         : fmin(RK_MAX_FACTOR,
                                                RK_SAFETY * pow(err, RK_ERROR_EXPONENT));
                if (rejected && factor > 1) factor = 1;
                h_abs *= factor;
                accepted = 1;
            } else if (isnan(err)) {
                snprintf(msg, n, "the joint's state is not finite at %.17g s into the "
                         "communication step", t);
                return TCPM_RANGE;
            } else {
                h_abs *= fmax(RK_MIN_FACTOR, RK_SAFETY * pow(err, RK_ERROR_EXPONENT));
                rejected = 1;
            }
        }
        t = t_new;
        y[0] = y_new[0];
        y[1] = y_new[1];
        f[0] = K[RK_N_STAGES][0];
        f[1] = K[RK_N_STAGES][1];
    }
    if (!(isfinite(y[0]) && isfinite(y[1]))) {
        snprintf(msg, n, "the joint's state is not finite after the step (theta = %g rad, "
                 "omega = %g rad/s)", y[0], y[1]);
        return TCPM_RANGE;
    }
    m->x[0] = y[0];
    m->x[1] = y[1];
    m->n_steps = steps;
    return 0;
}

/* ------------------------------------------------------------------ the core interface */

void core_init(tcpm_core *c) {
    tcpm_model *m = &c->m;
    memset(c, 0, sizeof *c);
    memcpy(m->p, P_START, sizeof m->p);
    m->L[0] = m->p[P_LREF1];
    m->L[1] = m->p[P_LREF2];
}

int core_cs_step(tcpm_core *c, double h, char *msg, size_t n) {
    tcpm_model before = c->m;
    int e = integrate(&c->m, h, msg, n);
    if (e) {
        c->m = before;
        return e;
    }
    c->time += h;
    return 0;
}

/* ---- variable access */

int core_get_real(tcpm_core *c, unsigned vr, double *v, const char *fn, char *msg, size_t n) {
    const tcpm_var *x = core_var(vr, V_F64, fn, msg, n);
    if (!x) return E_VR;
    const tcpm_model *m = &c->m;
    double F[2];
    switch (x->kind) {
    case J_TIME: *v = c->time; return 0;
    case J_LENGTH: *v = m->L[x->idx]; return 0;
    case J_OUT:
        if (x->idx == O_THETA || x->idx == O_OMEGA) {
            *v = m->x[x->idx];
            return 0;
        }
        forces(m, m->x[0], F);
        *v = F[x->idx - O_F1];
        return 0;
    case J_PARAM: *v = m->p[x->idx]; return 0;
    default: *v = x->f64; return 0;
    }
}

static int check_real(const tcpm_var *x, unsigned vr, double v, tcpm_set_rights rights,
                      const char *fn, char *msg, size_t n) {
    switch (x->kind) {
    case J_LENGTH:
        if (!rights.inputs) break;
        if (!(isfinite(v) && v > 0.0)) return input_out_of_range(x, v, fn, msg, n);
        return 0;
    case J_PARAM:
        if (!rights.state) {
            snprintf(msg, n, "%s: fixed parameter '%s' cannot be set in this state "
                     "(variability fixed: before the end of initialization)", fn, x->name);
            return E_FORBIDDEN;
        }
        return check_param(x->idx, v, fn, msg, n);
    case J_CONST:
        snprintf(msg, n, "%s: %s = %.17g is compiled into this joint FMU (requested %.17g); "
                 "rebuild it for another value", fn, x->name, x->f64, v);
        return E_FORBIDDEN;
    default:
        return not_settable(x, vr, fn, msg, n);
    }
    return input_not_now(x, fn, msg, n);
}

void core_set_real(tcpm_core *c, unsigned vr, double v) {
    const tcpm_var *x = &TCPM_VARS[vr];
    tcpm_model *m = &c->m;
    switch (x->kind) {
    case J_LENGTH: m->L[x->idx] = v; break;
    case J_PARAM: m->p[x->idx] = v; break;
    default: break;
    }
}

static int int_value(const tcpm_model *m, const tcpm_var *x) {
    return x->kind == J_IOUT ? m->n_steps : x->i32;
}

int core_check_state(tcpm_core *self, const tcpm_core *state, const char *fn, char *msg,
                     size_t n) {
    (void)self;
    const tcpm_model *m = &state->m;
    if (!isfinite(state->time)) BAD("%s: the state's time %g is not finite", fn, state->time);
    for (int i = 0; i < JOINT_NP; i++)
        if (check_param(i, m->p[i], fn, msg, n)) return E_VALUE;
    for (int i = 0; i < 2; i++) {
        if (!(isfinite(m->L[i]) && m->L[i] > 0.0))
            BAD("%s: the state's L_%d = %g m is not a finite length > 0", fn, i + 1, m->L[i]);
        if (!isfinite(m->x[i])) BAD("%s: the state's %s = %g is not finite", fn,
                                    i ? "omega" : "theta", m->x[i]);
    }
    if (m->n_steps < 0) BAD("%s: the state's step count %d is negative", fn, m->n_steps);
    return 0;
}
