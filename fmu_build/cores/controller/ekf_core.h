/* tcp-muscle: the MPC controller's estimator in C (controllers.estimator.EKF: the iterated
 * extended Kalman filter of (T, F[, d], surface node, thermometer reading) with the robust
 * gate, the tentative load jump, the load prior, covariance matching, the windowed innovation
 * monitor and its cross-check, a told length delay and the R_ref calibration).
 *
 * Sizes and tuning are compiled in from ekf_config.h, written with the generated functions
 * (ekf_gen.c) by controllers.ekf_codegen.write_ekf_sources(ekf, dest) from the Python EKF
 * object. Every value a step reads or changes is in tcpm_ekf (plain data, no pointers): an FMU
 * state is a memcpy of it. No allocation, no static mutable data. */
#ifndef TCPM_EKF_CORE_H
#define TCPM_EKF_CORE_H

#include "ekf_config.h"

/* measured channels of the innovation monitor, gate runs, noise scales and outlier counts */
enum { EKF_CH_LENGTH = 0, EKF_CH_TEMPERATURE = 1, EKF_CH_RESISTANCE = 2, EKF_NCH = 3 };

typedef struct {
    double x[EKF_N];                  /* T [K], F [N][, d [W]] at the latest measurement */
    double P[EKF_N * EKF_N];          /* covariance, row-major */
    int k;                            /* updates so far (1-based sample of the last one) */
    int jumps;                        /* detected (and not undone) load jumps */
    int have_y_prev, y_prev_k;        /* the last accepted contraction and its sample */
    double y_prev;
    double run[EKF_NCH];              /* signed run of gated samples per channel */
    int outliers[EKF_NCH];            /* samples gated as outliers per channel */
    double R_scale[EKF_NCH];          /* covariance-matching scale of each noise variance */
    /* the state before a tentative load jump (confirmed or undone at the next length) */
    int tentative;
    double t_x[EKF_N], t_P[EKF_N * EKF_N];
    int t_have_y_prev, t_y_prev_k, t_F_ref_at;
    double t_y_prev;
    int wary;                         /* the run has shown inconsistent measurements */
    double F_ref;                     /* [N] reference load (told, or settled after a jump) */
    int F_ref_at, F_ref_measured;
    double cross;                     /* [K] length-implied temperature minus the estimate */
    double T_amb;                     /* [K] the ambient the filter believes (EKF.s.T_amb: the
                                         jump test's cooling bound); reset sets EKF_T_AMB, a
                                         caller with a tunable ambient may set it after reset */
    int have_R_cal;                   /* calibrate_R_ref: the measured / model R_ref factor */
    double R_cal;
    /* a told length delay: the powers and ambients since the state's time (ring, oldest at
     * in_head), the temperatures / resistances held back (ring of EKF_DELAY + 1, NaN: none),
     * and the estimate brought forward to now */
    double in_p[EKF_DELAY_N], in_ta[EKF_DELAY_N];
    int in_head, in_count;
    double tb_T[EKF_TBUF_N], tb_R[EKF_TBUF_N];
    int tb_head, tb_count;
    double now_x[EKF_N], now_P[EKF_N * EKF_N];
    /* the powers of the last 5 s (ring, oldest at p_head) */
    double p_recent[EKF_P_RECENT_N];
    int p_head, p_count;
    /* the innovation monitor: per channel a window of nu^2/S and of the raw r^2 (rings, oldest
     * at w_head), the windowed mean, and the order in which channels first reported */
    double win[EKF_NCH][EKF_WINDOW], raw[EKF_NCH][EKF_WINDOW];
    int w_head[EKF_NCH], w_count[EKF_NCH];
    double mean[EKF_NCH];
    int m_order[EKF_NCH], m_n;
} tcpm_ekf;

typedef struct {
    double T, F, d;                 /* K, N, W (d = 0 without heat_disturbance) */
    double std_T, std_F, std_d;
    double z[EKF_NZ];               /* thermal nodes, core first (what the MPC predicts from) */
    double cov_zd[(EKF_NZ + 1) * (EKF_NZ + 1)];   /* row-major, rows z..., d (as EKF._pack) */
    int consistent, wary;
    double inconsistency, inconsistency_K, length_temperature_excess;
    int jumps, outliers_length, outliers_temperature;
    int outliers_resistance;        /* (appended to the agreed struct) */
} tcpm_estimate;

void tcpm_ekf_reset(tcpm_ekf *e, double T0, double F0);
/* length [m], T_meas [K], R_meas [Ohm]; a non-finite value = not measured this sample
 * (T_meas is read only when built with use_temperature, R_meas with use_resistance) */
void tcpm_ekf_update(tcpm_ekf *e, double length, double T_meas, double R_meas,
                     tcpm_estimate *out);
void tcpm_ekf_predict(tcpm_ekf *e, double power, double T_amb);
void tcpm_ekf_estimate(const tcpm_ekf *e, tcpm_estimate *out);   /* EKF.estimate */
/* 0 when every value is one a run can hold (finite where it must be, counts >= 0, ring
 * indices in range): the check of a deserialized FMU state */
int tcpm_ekf_check(const tcpm_ekf *e);

#endif
