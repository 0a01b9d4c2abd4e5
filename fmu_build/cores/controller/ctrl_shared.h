/* tcp-muscle controller cores: the few lines of the Python controllers written again in C that
 * the PID core (ctrl_core.c) and the MPC core (mpcctl_core.c) share: Python's min/max, the
 * strain table's interpolation (controllers/limits.py, StrainLimit.temperature), the reference
 * table's interpolation (experiments/scenarios.py, reference_from_points) and the voltage
 * drive's conversion (controllers/drive.py, VoltageDrive.voltage). Every function gives the
 * double the Python code gives. */
#ifndef CTRL_SHARED_H
#define CTRL_SHARED_H

#include <math.h>

/* Python's min(a, b) and max(a, b): the first argument unless the second is strictly smaller
 * (larger); the same value as the Python controller, signed zeros included */
static inline double pymin(double a, double b) { return b < a ? b : a; }
static inline double pymax(double a, double b) { return b > a ? b : a; }

/* StrainLimit.temperature: the tabulated strain-limit temperature [K] of load F [N] (-inf:
 * none allowed), interpolated less the interval's curvature error; loads[n], temps[n],
 * drops[n - 1] */
static inline double strain_table_temperature(const double *loads, const double *temps,
                                              const double *drops, int n, double F) {
    if (F <= loads[0]) return temps[0];
    if (F >= loads[n - 1]) return temps[n - 1];
    int i = 0;   /* np.searchsorted(loads, F) - 1: loads[i] < F <= loads[i + 1] */
    while (i + 1 < n - 1 && loads[i + 1] < F) i++;
    double a = temps[i], b = temps[i + 1];
    if (!isfinite(b)) return -INFINITY;
    double w = (F - loads[i]) / (loads[i + 1] - loads[i]);
    return pymin(a + w * (b - a), a) - 4 * w * (1 - w) * drops[i];
}

/* reference_from_points: the reference [1] at time tt [s] from the table (t[n] not
 * decreasing, y[n]): piecewise linear, a repeated time a step (the later row from that time
 * on), held before the first and after the last point (NumPy's operations, in its order) */
static inline double table_reference(const double *t, const double *y, int n, double tt) {
    if (n == 1) return y[0];
    int idx = -1;   /* np.searchsorted(t, tt, side="right") - 1: t[idx] <= tt < t[idx + 1] */
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2;
        if (t[mid] <= tt) lo = mid + 1; else hi = mid;
    }
    idx = lo - 1;
    if (idx < 0) idx = 0;
    if (idx > n - 1) idx = n - 1;
    int nxt = idx + 1 > n - 1 ? n - 1 : idx + 1;
    double t0 = t[idx], t1 = t[nxt];
    double w = t1 > t0 ? (tt - t0) / (t1 - t0) : 0.0;
    w = w < 0.0 ? 0.0 : (w > 1.0 ? 1.0 : w);   /* np.clip */
    double out = y[idx] + w * (y[nxt] - y[idx]);
    return tt < t[0] ? y[0] : out;
}

/* VoltageDrive.voltage: the voltage [V] for the planned power P [W] at the model's resistance
 * R [Ohm], V = (P R)^(1/2) clipped to [0, V_max]; *heats: the power it heats with, V^2 / R */
static inline double drive_voltage(double P, double R, double V_max, double *heats) {
    double V = pymin(sqrt(pymax(P, 0.0) * R), V_max);
    *heats = V * V / R;
    return V;
}

#endif
