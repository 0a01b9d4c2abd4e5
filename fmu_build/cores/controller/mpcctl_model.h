/* tcp-muscle MPC controller core: the state of the sampled MPC controller behind the FMI layer
 * (fmu_build/fmi/tcpm_core.h), Co-Simulation only; staged into an MPC controller FMU's
 * sources as tcpm_model.h. SI units throughout.
 *
 * The law is tcp_muscle.controllers.mpc.MPCController.control: the EKF's measurement update
 * (ekf_core.h), the temperature limit at each block end (mpcctl_limits.h), the MPC's solve
 * (mpc_core.h), the clip to [0, P_max], with a voltage drive the conversion with the model's
 * resistance, and the EKF's prediction with the applied power. Everything a step reads or
 * changes is plain data in tcpm_model (the EKF's and the MPC's states included), so an FMU
 * state is a copy; the QP solver's workspace is not state: it is allocated once when the
 * instance is created and attached by address (work), which a restored state keeps. */
#ifndef TCPM_MODEL_H
#define TCPM_MODEL_H

#include <stddef.h>

#include "ekf_core.h"
#include "mpc_core.h"

/* error codes of a step (the FMI layer's TCPM_CS_STATUS maps them) */
enum { TCPM_OK = 0, TCPM_RANGE, TCPM_OVERLOAD, TCPM_CONTACT, TCPM_CONVERGENCE, TCPM_ERROR };

/* the tunable parameters, in the variable table's order (MPCCTL_NP of them) */
enum { P_KSIGMA, P_BACKOFF_H, P_WIDEN_MAX, P_INC_MARGIN, P_INC_MAX, P_EXCESS_MAX, P_TMARGIN,
       P_VMAX, MPCCTL_NP };

/* the status output: what the last step did (the most severe) */
enum { ST_OK = 0, ST_SKIPPED = 1, ST_QP_FAILED = 2, ST_FAILED = 3 };

typedef struct {
    /* inputs: measured length [m], temperature [K] and resistance [Ohm] (not finite: not
     * measured), reference contraction [1], ambient temperature told [K] */
    double length, T_meas, R_meas, ref, Tamb;
    /* tunable parameters (P_*) */
    double p[MPCCTL_NP];
    /* controller state */
    tcpm_ekf ekf;
    tcpm_mpc mpc;
    double P_prev;                     /* the power applied in the last sample [W] */
    int have_last;                     /* last_T holds the last solve's block-end temperatures */
    double last_T[MPC_N];              /* [K] */
    long long n_samples;               /* samples taken since the start */
    double t_start;                    /* [s] the experiment's start time */
    /* what the last step computed (outputs) */
    double u, P;                       /* command (P_heat [W] or V [V]), the power it heats [W] */
    double y;                          /* measured contraction [1] (NaN: none) */
    double T_est, F_est, d_est, std_T, std_F, inconsistency;
    double T_limit, T_cap;             /* [K] the first block end's limit, the strain cap */
    double c_planned, r_next;          /* [1] planned contraction and reference at t + dt */
    double slack_max;                  /* [K] */
    int consistent, wary, jumps, outliers;
    int iterations;
    int status;                        /* ST_* of the last step */
    int n_skipped, n_qp_failed;        /* measurements skipped, QP failures so far */
    /* attached at instantiation, not state: the QP solver's workspace */
    tcpm_mpc_work *work;
} tcpm_model;

#endif
