/* tcp-muscle MPC core: MPC.solve of tcp_muscle.controllers.mpc (solver "gn") in C.
 *
 * Each step mirrors the Python method named in its comment, operation for operation:
 * _warm_plan (the previous plan shifted by one sample), the hard/soft choice (zero power cools
 * towards T_amb + d / G_low: with T0 and that below every limit the hard QP in the moves is
 * feasible, else the soft QP in moves and slacks), the Gauss-Newton loop (_linearise: the
 * affine rows phi, Gam, psi or, for a heat loss that is not affine, the generated mpc_lin;
 * _output_slopes: the generated continuation mpc_warm from the last path, mpc_cold from the
 * reference state when a residual is not within the guarantee; _qp_data: the condensed QP),
 * the feasibility check of the hard QP's result, the fallback to the soft QP and to the shifted
 * previous plan (status 1), and _planned_outputs (mpc_traj_T, mpc_traj_warm / mpc_traj_cold).
 * The QPs are solved by DAQP, hot-started from the active set of the last solution (kept in
 * the state), with a bounded number of iterations. No allocation in a solve. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mpc_core.h"
#include "mpc_data.h"
#include "mpc_gen.h"

#include "api.h"
#include "types.h"
#include "utils.h"

#define MPC_NT (MPC_N + MPC_K)      /* rows of the condensed trajectory: block ends, outputs */
#define MPC_INF ((double)DAQP_INF)


typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

typedef struct {
    DAQPWorkspace ws;
    DAQPProblem qp;
    int n, m;                      /* variables; constraints (bounds first, then rows) */
    double *H, *f, *A, *bu, *bl, *x, *lam;
    int *sense;
} qp_slot;

typedef struct {
    qp_slot hard, soft;
    int qp_iterations;             /* DAQP iterations of the last solve's QPs (diagnostics) */
    /* the generated functions' work */
    casadi_int iw[MPC_SZ_IW];
    double gw[MPC_SZ_W];
    const double *arg[MPC_SZ_ARG];
    double *res[MPC_SZ_RES];
    /* scratch of a solve */
    double T[MPC_NT];              /* block-end temperatures, then the output points' [K] */
    double G[MPC_NT * MPC_N];      /* their sensitivities to the moves, row-major [K/W] */
    double y[MPC_K], dy[MPC_K], res_[MPC_K], Fv[MPC_K];
    double X[3 * MPC_K], ST[3 * MPC_K], SF[3 * MPC_K], xref[3 * MPC_K];
    double J[MPC_K * MPC_N], wJ[MPC_K * MPC_N];
    double Hq[MPC_N * MPC_N], g[MPC_N], du0[MPC_N];
    double Hdu[MPC_N * MPC_N];     /* the move penalty's Hessian of the solve's tuning */
    double Tt[MPC_N], To[MPC_K];
#if !MPC_AFFINE
    double Gb[MPC_N * MPC_N], Go[MPC_K * MPC_N];   /* mpc_lin's, column-major */
#endif
} mpc_work;

size_t tcpm_mpc_sizeof(void) { return sizeof(tcpm_mpc); }
size_t tcpm_mpc_work_sizeof(void) { return sizeof(tcpm_mpc_work); }
size_t tcpm_mpc_result_sizeof(void) { return sizeof(tcpm_mpc_result); }
size_t tcpm_mpc_tuning_sizeof(void) { return sizeof(tcpm_mpc_tuning); }

int tcpm_mpc_tuning_check(const tcpm_mpc_tuning *t) {
    if (t == NULL) return -1;
    if (!(isfinite(t->P_max) && t->P_max > 0.0)) return -1;
    if (!isfinite(t->T_amb)) return -1;
    if (!(isfinite(t->G_low) && t->G_low > 0.0)) return -1;
    if (!(isfinite(t->rho) && t->rho >= 0.0)) return -1;
    if (!(isfinite(t->y_scale) && t->y_scale > 0.0)) return -1;
    if (!(isfinite(t->w_du) && t->w_du >= 0.0)) return -1;
    if (!(isfinite(t->tol) && t->tol >= 0.0)) return -1;
    if (t->max_iter < 1) return -1;
    return 0;
}

/* MPC._build: _Hdu = 2 * w_du * (Dm.T @ Dm) / P_max**2, Dm = I - (ones below the diagonal):
   Dm'Dm is 2 on the diagonal but its last entry 1, -1 beside it, exact small integers */
void tcpm_mpc_move_hessian(const tcpm_mpc_tuning *t, double *H) {
    const int N = MPC_N;
    double c = 2.0 * t->w_du, P2 = t->P_max * t->P_max;
    /* the zeros of Dm'Dm give +0.0 (c >= 0, P2 > 0 finite): only the three diagonals */
    memset(H, 0, sizeof(double) * (size_t)N * N);
    double off = c * -1.0 / P2;
    for (int i = 0; i < N; i++) {
        H[i * N + i] = c * (i < N - 1 ? 2.0 : 1.0) / P2;
        if (i + 1 < N) {
            H[i * N + i + 1] = off;
            H[(i + 1) * N + i] = off;
        }
    }
}

int tcpm_mpc_newton_restarts(const tcpm_mpc *m) { return m->newton_restarts; }
int tcpm_mpc_qp_iterations(const tcpm_mpc_work *w) {
    return w->p != NULL ? ((const mpc_work *)w->p)->qp_iterations : 0;
}

/* np.clip(x, lo, hi) = minimum(maximum(x, lo), hi); np.minimum / np.maximum */
static double npmin(double a, double b) { return (a != a) ? a : (b < a ? b : a); }
static double npmax(double a, double b) { return (a != a) ? a : (b > a ? b : a); }
static double npclip(double x, double lo, double hi) { return npmin(npmax(x, lo), hi); }

static void gen_call(mpc_work *w, gen_fn f, const double *const *in, int n_in,
                     double *const *out, int n_out) {
    for (int i = 0; i < n_in; i++) w->arg[i] = in[i];
    for (int i = 0; i < n_out; i++) w->res[i] = out[i];
    f(w->arg, w->res, w->iw, w->gw, 0);
}

/* ------------------------------------------------------------------------------ DAQP */
static void slot_free(qp_slot *s) {
    if (s->H != NULL) {
        free_daqp_workspace(&s->ws);
        free_daqp_ldp(&s->ws);
    }
    free(s->H); free(s->f); free(s->A); free(s->bu); free(s->bl); free(s->x); free(s->lam);
    free(s->sense);
    memset(s, 0, sizeof(*s));
}

/* a QP of n variables (bounds) and MPC_N rows; soft: the rows are [dT/du, -I] */
static int slot_init(qp_slot *s, int n, int soft) {
    int m = n + MPC_N;
    memset(s, 0, sizeof(*s));
    s->n = n;
    s->m = m;
    s->H = calloc((size_t)n * n, sizeof(double));
    s->f = calloc((size_t)n, sizeof(double));
    s->A = calloc((size_t)MPC_N * n, sizeof(double));
    s->bu = calloc((size_t)m, sizeof(double));
    s->bl = calloc((size_t)m, sizeof(double));
    s->x = calloc((size_t)n, sizeof(double));
    s->lam = calloc((size_t)m, sizeof(double));
    s->sense = calloc((size_t)m, sizeof(int));
    if (!s->H || !s->f || !s->A || !s->bu || !s->bl || !s->x || !s->lam || !s->sense) {
        slot_free(s);
        return -1;
    }
    /* a well-posed placeholder problem for the setup; every solve writes all of it */
    for (int i = 0; i < n; i++) {
        s->H[i * n + i] = 1.0;
        s->bu[i] = 1.0;
        s->bl[i] = -1.0;
    }
    for (int j = 0; j < MPC_N; j++) {
        s->A[j * n + j] = 1.0;
        if (soft) s->A[j * n + MPC_N + j] = -1.0;
        s->bu[n + j] = 1.0;
        s->bl[n + j] = -MPC_INF;
    }
    s->qp.n = n;
    s->qp.m = m;
    s->qp.ms = n;
    s->qp.H = s->H;
    s->qp.f = s->f;
    s->qp.A = s->A;
    s->qp.bupper = s->bu;
    s->qp.blower = s->bl;
    s->qp.sense = s->sense;
    s->qp.break_points = NULL;
    s->qp.nh = 0;
    s->qp.problem_type = 0;
    s->ws.settings = NULL;
    allocate_daqp_settings(&s->ws);
    if (s->ws.settings == NULL) {
        free(s->H);
        s->H = NULL;
        slot_free(s);
        return -1;
    }
    s->ws.settings->iter_limit = MPC_QP_ITER_LIMIT;
    s->ws.settings->eq_reduction = DAQP_EQ_REDUCTION_OFF;    /* no allocation in an update */
    if (setup_daqp(&s->qp, &s->ws, NULL) < 0) {
        /* setup_daqp freed its workspace */
        free(s->H);
        s->H = NULL;
        slot_free(s);
        return -1;
    }
    return 0;
}

/* solve the slot's QP (data written) hot-started from sense_in (NULL: cold); the active set
   of the solution into sense_out. 0 = solved, -1 = failed */
static int slot_solve(qp_slot *s, const int *sense_in, int *sense_out, int *iterations) {
    for (int i = 0; i < s->m; i++) s->sense[i] = sense_in != NULL ? sense_in[i] : 0;
    int mask = DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_v | DAQP_UPDATE_d |
               DAQP_UPDATE_sense;
    if (daqp_update_ldp(mask, &s->ws, &s->qp) < 0) return -1;
    DAQPResult r;
    memset(&r, 0, sizeof(r));
    r.x = s->x;
    r.lam = s->lam;
    daqp_solve(&r, &s->ws);
    *iterations += r.iter;
    if (r.exitflag < 0) return -1;
    /* the active set of the duals (as MPC._daqp_solve): nonzero = active, negative = lower */
    for (int i = 0; i < s->m; i++)
        sense_out[i] = s->lam[i] != 0.0 ? (s->lam[i] < 0.0 ? DAQP_ACTIVE | DAQP_LOWER
                                                           : DAQP_ACTIVE) : 0;
    return 0;
}

int tcpm_mpc_work_init(tcpm_mpc_work *w) {
    if (w == NULL) return -1;
    mpc_work *k = calloc(1, sizeof(mpc_work));
    w->p = NULL;
    if (k == NULL) return -1;
    if (slot_init(&k->hard, MPC_N, 0) != 0) {
        free(k);
        return -1;
    }
    if (slot_init(&k->soft, 2 * MPC_N, 1) != 0) {
        slot_free(&k->hard);
        free(k);
        return -1;
    }
    for (int i = 0; i < MPC_K; i++)
        for (int r = 0; r < 3; r++) k->xref[3 * i + r] = MPC_X_REF[r];
    w->p = k;
    return 0;
}

void tcpm_mpc_work_free(tcpm_mpc_work *w) {
    if (w == NULL || w->p == NULL) return;
    mpc_work *k = (mpc_work *)w->p;
    slot_free(&k->hard);
    slot_free(&k->soft);
    free(k);
    w->p = NULL;
}

void tcpm_mpc_reset(tcpm_mpc *m) { memset(m, 0, sizeof(*m)); }

/* ------------------------------------------------------------------------------ the model */
/* MPC._warm_plan: the previous plan shifted by one sample (or P_prev held), capped */
static void warm_plan(const tcpm_mpc *m, double P_max, double P_prev, const double *Pu,
                      double *ub) {
    for (int j = 0; j < MPC_N; j++) {
        double v = m->have_plan ? m->plan[MPC_SHIFT[j]] : npclip(P_prev, 0.0, P_max);
        ub[j] = npmin(v, Pu[j]);
    }
}

/* MPC._output_slopes: contraction and dc/dT at the output points' temperatures w->T[N..] */
static void output_slopes(tcpm_mpc *m, mpc_work *w, double F) {
    const double *To = w->T + MPC_N;
    for (int i = 0; i < MPC_K; i++) w->Fv[i] = F;
    double *out[6] = {w->y, w->dy, w->X, w->ST, w->SF, w->res_};
    int ok = 0;
    if (m->have_path) {
        const double *in[7] = {To, w->Fv, m->path_T, m->path_F, m->path_X, m->path_ST,
                               m->path_SF};
        gen_call(w, mpc_warm, in, 7, out, 6);
        ok = 1;
        for (int i = 0; i < MPC_K; i++)
            if (!(w->res_[i] <= MPC_RESIDUAL_GUARANTEE)) ok = 0;   /* also refuses NaN */
        if (!ok) m->newton_restarts++;
    }
    if (!ok) {
        const double *in[7] = {To, w->Fv, To, w->Fv, w->xref, NULL, NULL};
        gen_call(w, mpc_cold, in, 7, out, 6);
    }
    memcpy(m->path_T, To, sizeof(m->path_T));
    memcpy(m->path_F, w->Fv, sizeof(m->path_F));
    memcpy(m->path_X, w->X, sizeof(m->path_X));
    memcpy(m->path_ST, w->ST, sizeof(m->path_ST));
    memcpy(m->path_SF, w->SF, sizeof(m->path_SF));
    m->have_path = 1;
}

/* MPC._linearise: w->T (block ends, output points) and w->G (their dT/du, row-major) along
   ub, then the outputs and slopes */
static void linearise(tcpm_mpc *m, mpc_work *w, const double *z0, double F, double Tamb,
                      const double *ub, double d) {
#if MPC_AFFINE
    /* T = phi @ z0 + Gam @ (ub + d) + psi * T_amb */
    double ud[MPC_N];
    for (int j = 0; j < MPC_N; j++) ud[j] = ub[j] + d;
    for (int r = 0; r < MPC_NT; r++) {
        double a = 0.0, b = 0.0;
        for (int i = 0; i < MPC_NZ; i++) a += MPC_PHI[r][i] * z0[i];
        for (int j = 0; j < MPC_N; j++) b += MPC_GAM[r][j] * ud[j];
        w->T[r] = (a + b) + MPC_PSI[r] * Tamb;
    }
    memcpy(w->G, MPC_GAM, sizeof(w->G));
#else
    /* mpc_lin(z0, T_amb, ub, d) -> (Tb, Gb, To, Go), the matrices column-major */
    double *Gb = w->Gb, *Go = w->Go;
    const double *in[4] = {z0, &Tamb, ub, &d};
    double *out[4] = {w->T, Gb, w->T + MPC_N, Go};
    gen_call(w, mpc_lin, in, 4, out, 4);
    for (int r = 0; r < MPC_N; r++)
        for (int j = 0; j < MPC_N; j++) w->G[r * MPC_N + j] = Gb[j * MPC_N + r];
    for (int r = 0; r < MPC_K; r++)
        for (int j = 0; j < MPC_N; j++) w->G[(MPC_N + r) * MPC_N + j] = Go[j * MPC_K + r];
#endif
    output_slopes(m, w, F);
}

/* MPC._qp_data: the condensed Gauss-Newton QP in dP = u - ub (and the slacks if soft) into the
   slot's H, f, A, bounds (DAQP: the variables' bounds first, then the rows) */
static void qp_data(mpc_work *w, qp_slot *s, const tcpm_mpc_tuning *t, const double *ub,
                    const double *ref, double P_prev, const double *Tlim, const double *Pu,
                    int soft) {
    const int N = MPC_N, K = MPC_K;
    const double *Go = w->G + N * N;
    /* J and wJ stored transposed (a move's column contiguous over the output points) */
    for (int k = 0; k < K; k++) {
        double c = w->dy[k] / t->y_scale;
        for (int j = 0; j < N; j++) {
            double Jkj = Go[k * N + j] * c;                      /* Go * (dy / y_scale) */
            w->J[j * K + k] = Jkj;
            w->wJ[j * K + k] = MPC_W[k] * Jkj;                   /* w * J */
        }
    }
    for (int j = 0; j < N; j++) w->du0[j] = j == 0 ? ub[0] : ub[j] - ub[j - 1];
    w->du0[0] -= P_prev;
    /* J.T @ wJ and wJ.T @ e: each sum over the output points in their order, four sums at a
       time (independent chains of additions) */
    double e[MPC_K];
    for (int k = 0; k < K; k++) e[k] = (w->y[k] - ref[k]) / t->y_scale;
    for (int i = 0; i < N; i++) {
        const double *Ji = w->J + i * K;
        int j = 0;
        for (; j + 4 <= N; j += 4) {
            const double *a0 = w->wJ + j * K, *a1 = a0 + K, *a2 = a1 + K, *a3 = a2 + K;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            for (int k = 0; k < K; k++) {
                s0 += Ji[k] * a0[k];
                s1 += Ji[k] * a1[k];
                s2 += Ji[k] * a2[k];
                s3 += Ji[k] * a3[k];
            }
            w->Hq[i * N + j] = 2.0 * s0 + w->Hdu[i * N + j];
            w->Hq[i * N + j + 1] = 2.0 * s1 + w->Hdu[i * N + j + 1];
            w->Hq[i * N + j + 2] = 2.0 * s2 + w->Hdu[i * N + j + 2];
            w->Hq[i * N + j + 3] = 2.0 * s3 + w->Hdu[i * N + j + 3];
        }
        for (; j < N; j++) {
            const double *a0 = w->wJ + j * K;
            double s0 = 0.0;
            for (int k = 0; k < K; k++) s0 += Ji[k] * a0[k];
            w->Hq[i * N + j] = 2.0 * s0 + w->Hdu[i * N + j];
        }
        const double *wi = w->wJ + i * K;
        double ge = 0.0;
        for (int k = 0; k < K; k++) ge += wi[k] * e[k];
        double dm = i < N - 1 ? w->du0[i] - w->du0[i + 1] : w->du0[i];   /* Dm.T @ du0 */
        w->g[i] = 2.0 * ge + 2.0 * t->w_du * dm / (t->P_max * t->P_max);
    }
    const int n = s->n;
    memset(s->H, 0, sizeof(double) * (size_t)n * n);
    memset(s->A, 0, sizeof(double) * (size_t)N * n);
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < N; j++) {
            s->H[i * n + j] = w->Hq[i * N + j];
            s->A[i * n + j] = w->G[i * N + j];                  /* Gb */
        }
        s->f[i] = w->g[i];
        s->bl[i] = -ub[i];
        s->bu[i] = Pu[i] - ub[i];
        s->bu[n + i] = Tlim[i] - w->T[i];
        s->bl[n + i] = -MPC_INF;
    }
    if (soft) {
        /* the slacks in units of MPC_SLACK_SCALE K: the same QP, its Hessian's slack block
           eps_s * scale^2 instead of eps_s (far better conditioned for DAQP's Cholesky) */
        for (int i = 0; i < N; i++) {
            s->H[(N + i) * n + N + i] = MPC_EPS_S * (MPC_SLACK_SCALE * MPC_SLACK_SCALE);
            s->f[N + i] = t->rho * MPC_SLACK_SCALE;
            s->A[i * n + N + i] = -MPC_SLACK_SCALE;
            s->bl[N + i] = 0.0;
            s->bu[N + i] = MPC_INF;
        }
    }
}

/* MPC._planned_outputs (continue_path): block-end temperatures and the outputs along ub */
static void planned_outputs(tcpm_mpc *m, mpc_work *w, const double *z0, const double *ub,
                            double Tamb, double F, double d, double *Tt, double *y) {
    {
        const double *in[4] = {z0, ub, &Tamb, &d};
        double *out[2] = {Tt, w->To};
        gen_call(w, mpc_traj_T, in, 4, out, 2);
    }
    for (int i = 0; i < MPC_K; i++) w->Fv[i] = F;
    if (m->have_path) {
        const double *in[7] = {w->To, w->Fv, m->path_T, m->path_F, m->path_X, m->path_ST,
                               m->path_SF};
        double *out[2] = {y, w->res_};
        gen_call(w, mpc_traj_warm, in, 7, out, 2);
        int bad = 0;
        for (int i = 0; i < MPC_K; i++)
            if (!(w->res_[i] <= MPC_NEWTON_TOL)) bad = 1;      /* also catches NaN */
        if (!bad) return;
        m->newton_restarts++;
        double yc[MPC_K];
        const double *in2[2] = {w->To, w->Fv};
        double *out2[1] = {yc};
        gen_call(w, mpc_traj_cold, in2, 2, out2, 1);
        for (int i = 0; i < MPC_K; i++)
            if (!(w->res_[i] <= MPC_NEWTON_TOL)) y[i] = yc[i];
        return;
    }
    const double *in[2] = {w->To, w->Fv};
    double *out[1] = {y};
    gen_call(w, mpc_traj_cold, in, 2, out, 1);
}

static int all_finite(const double *v, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* ------------------------------------------------------------------------------ MPC.solve */
int tcpm_mpc_solve(tcpm_mpc *m, tcpm_mpc_work *wk, const tcpm_mpc_tuning *t, const double *z0,
                   double F, const double *ref, double P_prev, double T_amb, double d,
                   const double *T_limit, const double *P_upper, tcpm_mpc_result *res) {
    mpc_work *w = wk != NULL ? (mpc_work *)wk->p : NULL;
    double Pu[MPC_N], ub[MPC_N], dP[MPC_N];
    const int N = MPC_N;
    int it = 0, status = TCPM_MPC_OK;
    int tuned = tcpm_mpc_tuning_check(t) == 0;
    double P_max = tuned ? t->P_max : NAN;
    for (int j = 0; j < N; j++)
        Pu[j] = P_upper == NULL ? P_max : npclip(P_upper[j], 0.0, P_max);
    int valid = tuned && w != NULL && all_finite(z0, MPC_NZ) && isfinite(F) && all_finite(ref, MPC_K) &&
                isfinite(P_prev) && isfinite(T_amb) && isfinite(d) &&
                all_finite(T_limit, N) && (P_upper == NULL || all_finite(P_upper, N));
    if (!valid) {
        /* a refused input: the shifted previous plan (zero power before any), the last
           trajectory; the state is kept but for the plan's shift */
        for (int j = 0; j < N; j++) {
            double v = m->have_plan ? m->plan[MPC_SHIFT[j]] : 0.0;
            ub[j] = isfinite(Pu[j]) ? npmin(v, Pu[j]) : v;
        }
        memcpy(m->plan, ub, sizeof(ub));
        m->have_plan = 1;
        res->power = ub[0];
        memcpy(res->plan, ub, sizeof(ub));
        /* before any trajectory: the settings' ambient (else the solve's, else 0 K: finite) */
        double T_rest = t != NULL && isfinite(t->T_amb) ? t->T_amb : isfinite(T_amb) ? T_amb : 0.0;
        for (int j = 0; j < N; j++) res->temperatures[j] = m->have_last ? m->last_T[j] : T_rest;
        for (int i = 0; i < MPC_K; i++) res->outputs[i] = m->have_last ? m->last_y[i] : 0.0;
        res->iterations = 0;
        res->status = TCPM_MPC_QP_FAILED;
        res->slack_max = 0.0;
        return res->status;
    }
    w->qp_iterations = 0;
    tcpm_mpc_move_hessian(t, w->Hdu);
    warm_plan(m, P_max, P_prev, Pu, ub);
    /* zero power cools monotonically towards T_amb + d / G: the hard QP is feasible */
    double T_inf = T_amb + d / t->G_low;
    double zmax = z0[0], tmin = T_limit[0];
    for (int i = 1; i < MPC_NZ; i++) zmax = npmax(zmax, z0[i]);
    for (int j = 1; j < N; j++) tmin = npmin(tmin, T_limit[j]);
    int soft = !(zmax <= tmin && T_inf <= tmin);
    int sense_new[3 * MPC_N], sense_cur[3 * MPC_N];
    for (int attempt = 0; attempt < 2; attempt++) {
        qp_slot *s = soft ? &w->soft : &w->hard;
        int have = soft ? m->have_sense_soft : m->have_sense_hard;
        const int *saved = soft ? m->sense_soft : m->sense_hard;
        for (int i = 0; i < s->m; i++) sense_cur[i] = have ? saved[i] : 0;
        warm_plan(m, P_max, P_prev, Pu, ub);
        int failed = 0;
        for (int k = 1; k <= t->max_iter; k++) {
            it = k;
            linearise(m, w, z0, F, T_amb, ub, d);
            qp_data(w, s, t, ub, ref, P_prev, T_limit, Pu, soft);
            if (slot_solve(s, sense_cur, sense_new, &w->qp_iterations) != 0 || !all_finite(s->x, s->n)) {
                failed = 1;
                break;
            }
            for (int j = 0; j < N; j++) dP[j] = s->x[j];
            if (!soft) {
                /* the QP's T rows are exact (affine model): check feasibility */
                for (int j = 0; j < N && !failed; j++) {
                    double Tn = 0.0;
                    for (int i = 0; i < N; i++) Tn += w->G[j * N + i] * dP[i];
                    Tn = w->T[j] + Tn;
                    if (Tn > T_limit[j] + 1e-6 || ub[j] + dP[j] < -1e-6 ||
                        ub[j] + dP[j] > Pu[j] + 1e-6)
                        failed = 1;
                }
                if (failed) break;
            }
            double step = 0.0;
            for (int j = 0; j < N; j++) {
                ub[j] = npclip(ub[j] + dP[j], 0.0, Pu[j]);
                step = npmax(step, fabs(dP[j]));
            }
            memcpy(sense_cur, sense_new, sizeof(int) * (size_t)s->m);
            if (step <= t->tol * P_max) break;
        }
        if (failed) {
            if (soft) {
                m->have_sense_soft = 0;
                status = TCPM_MPC_QP_FAILED;
                warm_plan(m, P_max, P_prev, Pu, ub);
                break;
            }
            m->have_sense_hard = 0;
            soft = 1;
            continue;
        }
        if (soft) {
            memcpy(m->sense_soft, sense_cur, sizeof(m->sense_soft));
            m->have_sense_soft = 1;
        } else {
            memcpy(m->sense_hard, sense_cur, sizeof(m->sense_hard));
            m->have_sense_hard = 1;
        }
        break;
    }
    memcpy(m->plan, ub, sizeof(ub));
    m->have_plan = 1;
    planned_outputs(m, w, z0, ub, T_amb, F, d, res->temperatures, res->outputs);
    res->power = ub[0];
    memcpy(res->plan, ub, sizeof(ub));
    res->iterations = it;
    res->status = status;
    double smax = 0.0;
    int first = 1;
    for (int j = 0; j < N; j++) {             /* max(0.0, np.max(Tt - Tlim)) */
        double e = res->temperatures[j] - T_limit[j];
        smax = first ? e : npmax(smax, e);
        first = 0;
    }
    res->slack_max = smax > 0.0 ? smax : 0.0;
    memcpy(m->last_T, res->temperatures, sizeof(m->last_T));
    memcpy(m->last_y, res->outputs, sizeof(m->last_y));
    m->have_last = 1;
    return status;
}
