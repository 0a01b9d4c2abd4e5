/* tcp-muscle MPC controller core: MPCController.temperature_limits (controllers/mpc.py) in C,
 * the temperature limit at each block end of the MPC's plan from the estimate:
 *
 *     T_lim_j = min(T_max, max(T_strain(F + k_sigma std_F), T_low)) - back_j
 *     back_j  = max(T_margin, k sigma_j) [+ the inconsistency's margin] [+ the length's excess]
 *
 * sigma_j^2 = v_j cov_zd v_j^T, v_j = (dT_j/dz0, dT_j/dd) at the block end j, the tube held
 * beyond the backoff horizon; k = k_sigma, widened by sqrt(inconsistency) (at most widen_max)
 * while the measurements contradict the model. Same operations as the Python method. */
#ifndef MPCCTL_LIMITS_H
#define MPCCTL_LIMITS_H

#include <math.h>

#include "ctrl_shared.h"

/* the controller's back-off settings (MPCController fields, MPC settings T_max, T_margin) */
typedef struct {
    double T_max, T_margin;            /* K */
    double k_sigma;                    /* 1 */
    double backoff_horizon;            /* s */
    double widen_max;                  /* 1 */
    double inconsistent_margin, inconsistent_max, length_excess_max;   /* K */
} mpcctl_backoff;

/* what temperature_limits reads of the estimate */
typedef struct {
    const double *cov_zd;              /* (nz + 1) x (nz + 1), row-major: nodes (core first), d */
    double F, std_F;                   /* N */
    int consistent, wary;
    double inconsistency;              /* 1 */
    double inconsistency_K, length_temperature_excess;   /* K */
} mpcctl_estimate_view;

/* the strain table (StrainLimit): n = 0 for none */
typedef struct {
    int n;
    const double *loads, *temps, *drops;
    double T_low;
} mpcctl_strain;

/* Tlim[N] [K] at the block ends; returns the strain limit's temperature [K] (inf: none).
 * node_times[N] [s], dT_dz0[N * nz] (row-major), dT_dd[N] [K/W]. */
static inline double mpcctl_temperature_limits(int N, int nz, const double *node_times,
                                               const double *dT_dz0, const double *dT_dd,
                                               const mpcctl_backoff *b,
                                               const mpcctl_estimate_view *e,
                                               const mpcctl_strain *st, double *Tlim) {
    int jb = 0;   /* np.searchsorted(node_times, backoff_horizon): first node_times >= H */
    while (jb < N && node_times[jb] < b->backoff_horizon) jb++;
    double k = b->k_sigma;
    if (!e->consistent) k *= pymin(sqrt(pymax(e->inconsistency, 1.0)), b->widen_max);
    int add_inc = !e->consistent, add_wary = e->wary;
    double inc = pymin(pymax(b->inconsistent_margin, e->inconsistency_K), b->inconsistent_max);
    double wary = pymin(pymax(e->length_temperature_excess, 0.0), b->length_excess_max);
    double T_cap = b->T_max, T_strain = INFINITY;
    if (st->n > 0) {
        double F_hi = pymax(e->F, 0.0) + b->k_sigma * e->std_F;
        T_strain = strain_table_temperature(st->loads, st->temps, st->drops, st->n, F_hi);
        T_cap = pymin(T_cap, pymax(T_strain, st->T_low));
    }
    int m = nz + 1;
    for (int i = 0; i < N; i++) {
        int j = i < jb ? i : jb;
        if (j > N - 1) j = N - 1;
        double v[8];
        for (int a = 0; a < nz; a++) v[a] = dT_dz0[j * nz + a];
        v[nz] = dT_dd[j];
        double var = 0.0;   /* einsum("ij,jk,ik->i"): the sum over j, then k */
        for (int a = 0; a < m; a++)
            for (int c = 0; c < m; c++) var += v[a] * e->cov_zd[a * m + c] * v[c];
        double back = pymax(b->T_margin, k * sqrt(pymax(var, 0.0)));
        if (add_inc) back = back + inc;
        if (add_wary) back = back + wary;
        Tlim[i] = T_cap - back;
    }
    return T_strain;
}

#endif
