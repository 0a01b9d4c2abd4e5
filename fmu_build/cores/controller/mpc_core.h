/* tcp-muscle MPC core: one solve of the contraction MPC (tcp_muscle.controllers.mpc.MPC, the
 * Gauss-Newton solver "gn") in plain C99, libc and libm only.
 *
 * Sizes (MPC_N moves, MPC_K output points, MPC_M samples, MPC_NZ thermal nodes), the model's
 * tables and the solver's fixed constants are compiled in from mpc_config.h / mpc_data.h,
 * written by
 * tcp_muscle.controllers.mpc_codegen.write_mpc_sources(mpc, dest) from the Python MPC object;
 * the prediction's formulas are CasADi's C of the Python MPC's Functions (mpc_gen.c); the QP is
 * solved by DAQP.
 *
 * The per-run scalars of the settings (power limit, ambient, weights, stop rule) are run-time
 * data, tcpm_mpc_tuning, passed to every solve: one compiled library serves every MPC of the
 * same model and grid. What derives from them (the move-penalty Hessian) is computed in C by
 * the Python formula in its order of operations; G_low, the smallest secant conductance at the
 * settings' ambient, is given by the caller (the model's formula lives in Python; the
 * controller FMU compiles in its settings' value, mpc_tuning.h).
 *
 * tcpm_mpc is plain data (no pointers): a copy of it is a saved state, and a solve from a
 * restored copy continues bit for bit. tcpm_mpc_work holds what is not state (DAQP's
 * workspaces, scratch), allocated once by tcpm_mpc_work_init; a solve allocates nothing. */
#ifndef TCPM_MPC_CORE_H
#define TCPM_MPC_CORE_H

#include <stddef.h>

#include "mpc_config.h"

/* the status of a solve */
enum { TCPM_MPC_OK = 0, TCPM_MPC_QP_FAILED = 1 };

/* the run-time settings of a solve (plain data; the caller's, never changed by the core) */
typedef struct {
    double P_max;                  /* W, power limit (> 0) */
    double T_amb;                  /* K, the settings' ambient (temperatures of a refused first
                                      input); the solve's ambient is its T_amb argument */
    double G_low;                  /* W/K (> 0), smallest secant conductance at the settings'
                                      ambient: zero power cools towards T_amb + d / G_low */
    double rho;                    /* L1 penalty per K of violation per node (>= 0) */
    double y_scale;                /* contraction error scale [1] (> 0) */
    double w_du;                   /* move penalty (>= 0) */
    double tol;                    /* Gauss-Newton stop: max |dP| / P_max (>= 0) */
    int max_iter;                  /* Gauss-Newton iterations per sample (>= 1) */
} tcpm_mpc_tuning;

typedef struct {
    double plan[MPC_N];            /* the last plan [W] (shifted by one sample for the next) */
    int have_plan;                 /* plan holds a solve's plan */
    /* the QP's active set at the last solution (DAQP's constraint states): hot start of the
       next sample's QP, hard (bounds then temperature rows) and soft (bounds of the moves and
       slacks, then the rows) */
    int sense_hard[2 * MPC_N];
    int sense_soft[3 * MPC_N];
    int have_sense_hard, have_sense_soft;
    /* the continuation path: the output points' temperatures [K], load [N], equilibria
       (eps_r, theta_c, R_c) and their slopes d/dT, d/dF at the last linearisation */
    double path_T[MPC_K], path_F[MPC_K];
    double path_X[3 * MPC_K], path_ST[3 * MPC_K], path_SF[3 * MPC_K];
    int have_path;
    int newton_restarts;           /* continuations that fell back to the reference start */
    /* the last result's trajectory (returned with a refused input) */
    double last_T[MPC_N], last_y[MPC_K];
    int have_last;
} tcpm_mpc;

typedef struct {
    void *p;                       /* the DAQP workspaces and scratch (mpc_core.c) */
} tcpm_mpc_work;

typedef struct {
    double power;                  /* W, first move */
    double plan[MPC_N];            /* W */
    double temperatures[MPC_N];    /* K, block ends along the plan */
    double outputs[MPC_K];         /* 1, contraction at the output points */
    int iterations, status;        /* status 0 ok, 1 qp_failed (shifted previous plan) */
    double slack_max;              /* K */
} tcpm_mpc_result;

int tcpm_mpc_work_init(tcpm_mpc_work *w);      /* allocates once; 0 = ok */
void tcpm_mpc_work_free(tcpm_mpc_work *w);
void tcpm_mpc_reset(tcpm_mpc *m);
/* 0 if every field of t is in its range (above), else -1 (also for NULL) */
int tcpm_mpc_tuning_check(const tcpm_mpc_tuning *t);
/* the move penalty's Hessian 2 w_du Dm'Dm / P_max^2 of t, row-major [MPC_N * MPC_N] */
void tcpm_mpc_move_hessian(const tcpm_mpc_tuning *t, double *H);
/* MPC.solve with the settings t: z0[MPC_NZ] K, F N, ref[MPC_K] 1, P_prev W, T_amb K, d W,
   T_limit[MPC_N] K, P_upper[MPC_N] W or NULL (= t->P_max). Returns res->status. A non-finite
   input or a tuning out of range (tcpm_mpc_tuning_check) gives the shifted previous plan (zero
   power before any plan) with status 1, as a failed QP does. */
int tcpm_mpc_solve(tcpm_mpc *m, tcpm_mpc_work *w, const tcpm_mpc_tuning *t, const double *z0,
                   double F, const double *ref, double P_prev, double T_amb, double d,
                   const double *T_limit, const double *P_upper, tcpm_mpc_result *res);

/* the sizes of the structs (for callers that allocate them from elsewhere, e.g. ctypes) */
size_t tcpm_mpc_sizeof(void);
size_t tcpm_mpc_work_sizeof(void);
size_t tcpm_mpc_result_sizeof(void);
size_t tcpm_mpc_tuning_sizeof(void);
/* continuations that fell back to the reference start so far (diagnostics) */
int tcpm_mpc_newton_restarts(const tcpm_mpc *m);
/* DAQP iterations of the last solve's QPs (diagnostics) */
int tcpm_mpc_qp_iterations(const tcpm_mpc_work *w);

#endif
