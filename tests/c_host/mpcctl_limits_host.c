/* The MPC core's temperature limits (fmu_build/cores/controller/mpcctl_limits.h) as one
 * exported function, for tests/test_controller_fmu_mpc.py to call with ctypes against
 * MPCController.temperature_limits, and the preview table's interpolation. */
#include "mpcctl_limits.h"

double tcpm_test_temperature_limits(int N, int nz, const double *node_times,
                                    const double *dT_dz0, const double *dT_dd,
                                    const double *settings, const double *cov_zd, double F,
                                    double std_F, int consistent, int wary,
                                    double inconsistency, double inconsistency_K,
                                    double length_excess, int n_strain, const double *loads,
                                    const double *temps, const double *drops, double T_low,
                                    double *Tlim) {
    mpcctl_backoff b = {settings[0], settings[1], settings[2], settings[3], settings[4],
                        settings[5], settings[6], settings[7]};
    mpcctl_estimate_view e = {cov_zd, F, std_F, consistent, wary, inconsistency,
                              inconsistency_K, length_excess};
    mpcctl_strain st = {n_strain, loads, temps, drops, T_low};
    return mpcctl_temperature_limits(N, nz, node_times, dT_dz0, dT_dd, &b, &e, &st, Tlim);
}

/* the preview table's interpolation (ctrl_shared.h) at n_q times */
void tcpm_test_table_reference(const double *t, const double *y, int n, const double *tq,
                               int n_q, double *out) {
    for (int i = 0; i < n_q; i++) out[i] = table_reference(t, y, n, tq[i]);
}
