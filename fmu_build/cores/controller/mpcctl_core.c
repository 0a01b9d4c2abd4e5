/* tcp-muscle MPC controller core: the variable access of the FMI layer (fmi/tcpm_core.h) for
 * the sampled MPC controller of tcpm_model.h (mpcctl_model.h); the layer's tcpm_common.c does
 * the value-reference lookup, the FMU states and the checks of the experiment and of a step,
 * ctrl_interface.h and cs_only_core.h what this core shares with the PID core and with every
 * Co-Simulation-only core.
 *
 * One Co-Simulation step is one sample, MPCController.control (controllers/mpc.py) in C:
 *   1. the EKF's measurement update with the inputs set for t (ekf_core.h): a length that is
 *      not finite or outside (0, CTRL_LENGTH_MAX] m, a temperature or resistance that is not
 *      finite or not above 0, is not measured this sample (status 1); the estimate is then
 *      the prediction;
 *   2. the temperature limit at each block end (mpcctl_limits.h: back-off from the estimate's
 *      covariance, widened while inconsistent, the strain limit at F + k_sigma std_F);
 *   3. the reference over the horizon, r(t + MPC_OUT_TIMES): the compiled-in preview table
 *      (CTRL_PREVIEW_N rows) interpolated as reference_from_points does, or without one the
 *      input contraction_ref held over the horizon;
 *   4. the MPC's solve (mpc_core.h) from the estimate's nodes, load and disturbance; a failed
 *      QP gives the shifted previous plan (status 2);
 *   5. the first move clipped to [0, P_max] (a non-finite one: 0 W); with a voltage drive the
 *      voltage of the model's resistance at the sample's mid-point temperature;
 *   6. the EKF's prediction over the sample with the power applied.
 * The command is the output over [t, t + dt]. Another step size is refused (a message naming
 * it). A step whose values overflow keeps the state of its start and commands 0 W (status 3):
 * no NaN ever leaves the FMU. No allocation after instantiation: the QP solver's workspace is
 * allocated once in core_open. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ctrl_gen.h"
#include "ctrl_shared.h"
#include "ctrl_sizes.h"
#include "mpc_tuning.h"
#include "mpcctl_limits.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#define CS_ONLY_ATTACHES_NOTHING 0   /* the QP solver's workspace: core_open below */
#define CS_ONLY_NP MPCCTL_NP
#define CTRL_MEASURES_T_R 1
#include "ctrl_interface.h"   /* with cs_only_core.h: the kinds C_*, the parameter table,
                                 * call, check_real */

/* the Float64 outputs (C_OUT idx) and the Int32/Boolean ones (C_IOUT idx) */
enum { O_U, O_P, O_Y, O_RNEXT, O_CPLAN, O_TEST, O_FEST, O_DEST, O_STDT, O_STDF, O_TLIM,
       O_TCAP, O_SLACK, O_INC };
enum { I_STATUS, I_NSKIPPED, I_NQPFAIL, I_ITER, I_JUMPS, I_OUTLIERS, I_CONSISTENT, I_WARY };

/* the MPC's per-run settings, compiled in from the Python controller's (mpc_tuning.h) */
static const tcpm_mpc_tuning MPC_TUNING = MPC_TUNING_INIT;
#if CTRL_PREVIEW_N
static const double PREVIEW_T[CTRL_PREVIEW_N] = CTRL_PREVIEW_T;
static const double PREVIEW_Y[CTRL_PREVIEW_N] = CTRL_PREVIEW_Y;
#endif

#if CTRL_DRIVE
/* the model's contraction [1] at the temperature T [K] and the load F [N] */
static double contraction(double T, double F) { return call2(ctrl_contraction, T, F); }
#endif

#if CTRL_PREVIEW_N
/* the sample's time, as the Python loop has it (start + k dt, not a sum of steps) */
static double sample_time(const tcpm_model *m) {
    return m->t_start + (double)m->n_samples * CTRL_DT;
}
#endif

/* one sample (MPCController.control; see the file's comment) */
static void sample(tcpm_model *m) {
    const double *p = m->p;
    int skipped = 0;
    double length = m->length;
    if (!(isfinite(length) && length > 0.0 && length <= CTRL_LENGTH_MAX)) {
        length = NAN;   /* not measured this sample */
        skipped = 1;
    }
    double T_meas = NAN;
#if CTRL_USE_T
    if (isfinite(m->T_meas) && m->T_meas > 0.0) T_meas = m->T_meas;
    else skipped = 1;
#endif
    double R_meas = NAN;
#if CTRL_USE_R
    if (isfinite(m->R_meas) && m->R_meas > 0.0) R_meas = m->R_meas;
    else skipped = 1;
#endif
    tcpm_estimate est;
    tcpm_ekf_update(&m->ekf, length, T_meas, R_meas, &est);
    /* the temperature limits */
    mpcctl_backoff b = {CTRL_T_MAX, p[P_TMARGIN], p[P_KSIGMA], p[P_BACKOFF_H], p[P_WIDEN_MAX],
                        p[P_INC_MARGIN], p[P_INC_MAX], p[P_EXCESS_MAX]};
    mpcctl_estimate_view ev = {est.cov_zd, est.F, est.std_F, est.consistent, est.wary,
                               est.inconsistency, est.inconsistency_K,
                               est.length_temperature_excess};
#if CTRL_STRAIN
    mpcctl_strain st = {CTRL_STRAIN_N, STRAIN_LOADS, STRAIN_TEMPS, STRAIN_DROP,
                        CTRL_STRAIN_T_LOW};
#else
    mpcctl_strain st = {0, NULL, NULL, NULL, 0.0};
#endif
    double Tlim[MPC_N];
    double T_strain = mpcctl_temperature_limits(MPC_N, MPC_NZ, MPC_NODE_TIMES, &MPC_DT_DZ0[0][0],
                                                MPC_DT_DD, &b, &ev, &st, Tlim);
    /* the reference over the horizon */
    double ref[MPC_K];
#if CTRL_PREVIEW_N
    double t = sample_time(m);
    for (int k = 0; k < MPC_K; k++)
        ref[k] = table_reference(PREVIEW_T, PREVIEW_Y, CTRL_PREVIEW_N, t + MPC_OUT_TIMES[k]);
#else
    for (int k = 0; k < MPC_K; k++) ref[k] = m->ref;
#endif
    double F_hat = pymax(est.F, 0.0);
    const double *P_upper = NULL;
#if CTRL_DRIVE
    double Pu[MPC_N];
    double c_hat = contraction(est.T, F_hat);
    double V2 = p[P_VMAX] * p[P_VMAX];
    for (int j = 0; j < MPC_N; j++) {
        double Tp = est.T;
        if (m->have_last) Tp = pymax(Tp, m->last_T[j]);
        Pu[j] = V2 / resistance(Tp, c_hat);
    }
    P_upper = Pu;
#endif
    tcpm_mpc_result res;
    tcpm_mpc_solve(&m->mpc, m->work, &MPC_TUNING, est.z, F_hat, ref, m->P_prev, m->Tamb, est.d, Tlim,
                   P_upper, &res);
    memcpy(m->last_T, res.temperatures, sizeof m->last_T);
    m->have_last = 1;
    double P = pymin(pymax(res.power, 0.0), CTRL_P_MAX);   /* np.clip */
    if (!isfinite(P)) P = 0.0;
    double u = P;
#if CTRL_DRIVE
    double T_mid = 0.5 * (est.T + res.temperatures[0]);
    u = drive_voltage(P, resistance(T_mid, c_hat), p[P_VMAX], &P);
#endif
    tcpm_ekf_predict(&m->ekf, P, m->Tamb);
    m->P_prev = P;
    /* outputs */
    m->u = u;
    m->P = P;
    m->y = isfinite(length) ? (CTRL_L0 - length) / CTRL_L0 : NAN;
    m->r_next = ref[0];
    m->c_planned = res.outputs[0];
    m->T_est = est.T;
    m->F_est = est.F;
    m->d_est = est.d;
    m->std_T = est.std_T;
    m->std_F = est.std_F;
    m->inconsistency = est.inconsistency;
    m->T_limit = Tlim[0];
    m->T_cap = pymin(CTRL_T_MAX, pymax(T_strain, st.n ? st.T_low : -INFINITY));
    m->slack_max = res.slack_max;
    m->consistent = est.consistent ? 1 : 0;
    m->wary = est.wary ? 1 : 0;
    m->jumps = est.jumps;
    m->outliers = est.outliers_length + est.outliers_temperature;
    m->iterations = res.iterations;
    m->status = ST_OK;
    if (skipped) {
        m->status = ST_SKIPPED;
        if (m->n_skipped < 2147483647) m->n_skipped++;
    }
    if (res.status != 0) {
        m->status = ST_QP_FAILED;
        if (m->n_qp_failed < 2147483647) m->n_qp_failed++;
    }
    m->n_samples++;
}

/* the MPC's state (mpc_core.h) holds values a run can hold: flags 0 or 1, a finite plan
 * within [0, P_max], finite continuation path and trajectory where they are marked valid */
static int mpc_state_ok(const tcpm_mpc *s) {
    const int flags[] = {s->have_plan, s->have_sense_hard, s->have_sense_soft, s->have_path,
                         s->have_last};
    for (size_t i = 0; i < sizeof flags / sizeof flags[0]; i++)
        if (flags[i] != 0 && flags[i] != 1) return 0;
    if (s->newton_restarts < 0) return 0;
    for (int j = 0; j < MPC_N; j++) {
        if (s->have_plan && !(s->plan[j] >= 0.0 && s->plan[j] <= CTRL_P_MAX)) return 0;
        if (s->have_last && !isfinite(s->last_T[j])) return 0;
    }
    for (int k = 0; k < MPC_K; k++) {
        if (s->have_last && !isfinite(s->last_y[k])) return 0;
        if (s->have_path && !(isfinite(s->path_T[k]) && isfinite(s->path_F[k]))) return 0;
    }
    if (s->have_path)
        for (int k = 0; k < 3 * MPC_K; k++)
            if (!(isfinite(s->path_X[k]) && isfinite(s->path_ST[k]) && isfinite(s->path_SF[k])))
                return 0;
    return 1;
}

/* every value a step leaves that an output or the next step reads is finite */
static int step_finite(const tcpm_model *m) {
    const double v[] = {m->u, m->P, m->P_prev, m->T_est, m->F_est, m->d_est, m->std_T, m->std_F,
                        m->T_limit, m->T_cap, m->c_planned, m->slack_max, m->inconsistency};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        if (!isfinite(v[i])) return 0;
    for (int j = 0; j < MPC_N; j++)
        if (!isfinite(m->last_T[j])) return 0;
    return tcpm_ekf_check(&m->ekf) == 0;
}

/* ------------------------------------------------------------------ the core interface */

void core_init(tcpm_core *c) {
    tcpm_model *m = &c->m;
    tcpm_mpc_work *w = m->work;   /* attached by core_open: kept (fmi3Reset) */
    memset(c, 0, sizeof *c);
    m->work = w;
    m->length = CTRL_START_LENGTH;
    m->T_meas = NAN;
    m->R_meas = NAN;
    m->ref = 0.0;
    m->Tamb = CTRL_T_AMB;
    memcpy(m->p, P_START, sizeof m->p);
    tcpm_ekf_reset(&m->ekf, CTRL_T0, CTRL_F0);
    tcpm_mpc_reset(&m->mpc);
    m->P_prev = 0.0;
    tcpm_estimate est;
    tcpm_ekf_estimate(&m->ekf, &est);
    m->y = NAN;
    m->T_est = est.T;
    m->F_est = est.F;
    m->d_est = est.d;
    m->std_T = est.std_T;
    m->std_F = est.std_F;
    m->T_limit = CTRL_T_MAX - P_START[P_TMARGIN];
    m->T_cap = CTRL_T_MAX;
    m->consistent = 1;
    for (int j = 0; j < MPC_N; j++) m->last_T[j] = CTRL_T0;
}

int core_open(tcpm_core *c, const char *resources, char *msg, size_t n) {
    (void)resources;
    if (n) msg[0] = '\0';
    tcpm_mpc_work *w = calloc(1, sizeof *w);
    if (!w || tcpm_mpc_work_init(w) != 0) {
        free(w);
        snprintf(msg, n, "instantiation: out of memory (the QP solver's workspace)");
        return TCPM_ERROR;
    }
    c->m.work = w;
    return 0;
}

void core_close(tcpm_core *c) {
    if (c->m.work) {
        tcpm_mpc_work_free(c->m.work);
        free(c->m.work);
        c->m.work = NULL;
    }
}

void core_restore(tcpm_core *c, const tcpm_core *state) {
    tcpm_mpc_work *w = c->m.work;   /* the instance's own workspace, never the state's */
    *c = *state;
    c->m.work = w;
}

int core_exit_init(tcpm_core *c, const char *fn, char *msg, size_t n) {
    (void)fn; (void)msg; (void)n;
    c->m.t_start = c->time;   /* every value was checked when it was set */
    c->m.n_samples = 0;
    return 0;
}

/* a value overflowed: the state of the step's start, zero power, the status raised; never a
 * NaN out (the estimator predicts with the zero power where it stays finite) */
static void failed_step(tcpm_model *m, const tcpm_model *before) {
    int skipped = m->n_skipped, failed = m->n_qp_failed;
    *m = *before;
    m->n_skipped = skipped;
    m->n_qp_failed = failed;
    m->u = m->P = m->P_prev = 0.0;
    m->status = ST_FAILED;
    tcpm_ekf trial = m->ekf;
    tcpm_ekf_predict(&trial, 0.0, m->Tamb);
    if (tcpm_ekf_check(&trial) == 0) m->ekf = trial;
    m->n_samples++;
}

/* ---- variable access: the outputs (ctrl_interface.h reads and sets the rest) */

static double out_value(const tcpm_model *m, int idx) {
    switch (idx) {
    case O_U: return m->u;
    case O_P: return m->P;
    case O_Y: return isnan(m->y) ? 0.0 : m->y;
    case O_RNEXT: return m->r_next;
    case O_CPLAN: return m->c_planned;
    case O_TEST: return m->T_est;
    case O_FEST: return m->F_est;
    case O_DEST: return m->d_est;
    case O_STDT: return m->std_T;
    case O_STDF: return m->std_F;
    case O_TLIM: return m->T_limit;
    case O_TCAP: return m->T_cap;
    case O_SLACK: return m->slack_max;
    case O_INC: return m->inconsistency;
    default: return 0.0;
    }
}

static int int_value(const tcpm_model *m, const tcpm_var *x) {
    const int out[] = {[I_STATUS] = m->status, [I_NSKIPPED] = m->n_skipped,
                       [I_NQPFAIL] = m->n_qp_failed, [I_ITER] = m->iterations,
                       [I_JUMPS] = m->jumps, [I_OUTLIERS] = m->outliers,
                       [I_CONSISTENT] = m->consistent, [I_WARY] = m->wary};
    if (x->kind != C_IOUT) return x->i32;
    return x->idx >= 0 && x->idx < (int)(sizeof out / sizeof out[0]) ? out[x->idx] : 0;
}

/* a deserialized state's controller values (ctrl_interface.h checked the rest) */
static int check_state_values(const tcpm_model *m, const char *fn, char *msg, size_t n) {
    if (!step_finite(m) || !isfinite(m->t_start) || !isfinite(m->r_next))
        BAD("%s: the state holds a controller value that is not finite", fn);
    if (tcpm_ekf_check(&m->ekf) != 0) BAD("%s: the state's estimator values are out of range", fn);
    if (!mpc_state_ok(&m->mpc)) BAD("%s: the state's MPC values are out of range", fn);
    if (!(m->u >= 0.0 && m->P >= 0.0 && m->P_prev >= 0.0 && m->P_prev <= CTRL_P_MAX))
        BAD("%s: the state's command is out of range", fn);
    if ((m->have_last != 0 && m->have_last != 1) || (m->consistent != 0 && m->consistent != 1)
        || (m->wary != 0 && m->wary != 1) || m->status < ST_OK || m->status > ST_FAILED
        || m->n_skipped < 0 || m->n_qp_failed < 0 || m->n_samples < 0 || m->iterations < 0
        || m->jumps < 0 || m->outliers < 0)
        BAD("%s: the state's flags are not those of a controller state", fn);
    return 0;
}
