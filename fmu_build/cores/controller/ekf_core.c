/* tcp-muscle: the MPC controller's estimator in C, the same numbers as
 * controllers.estimator.EKF (see ekf_core.h). The model's formulas are the generated
 * functions of ekf_gen.c (CasADi, from the Python filter's own Functions): ekf_h (contraction
 * and its slopes), ekf_f (the one-node thermal step and its derivatives), ekf_gate (the robust
 * weight of an innovation), ekf_h_resistance (self-sensing) and ekf_thermal_f (the thermal
 * states' right-hand side with a surface node or a thermometer lag). This file is the update
 * around them, written in the order of the Python operations where the rounding depends on
 * it, with Python's min/max, hypot and x ** 2 and NumPy's clip rules, and the small products
 * summed as NumPy's OpenBLAS sums them.
 *
 * Sizes: n = EKF_N states (T, F[, d], then a surface node and / or the thermometer's reading);
 * at most two rows in an update (length and temperature or resistance, or length and the load
 * prior), so the innovation covariance S is 1x1 or 2x2, solved by LU with partial pivoting
 * (as numpy.linalg.solve, LAPACK getrf/getrs). A told length delay of EKF_DELAY samples
 * (EKF_FRAC of a sample less when it is not a whole number) keeps the state at the latest
 * length's time, holds the temperature or resistance back by as much and brings the estimate
 * forward with the stored powers (now_x, now_P). Bit for bit with the Python filter except
 * with a surface node or a thermometer lag (the matrix exponential: scipy's Pade there, this
 * file's here, equal to rounding). */
#include <float.h>
#include <math.h>
#include <string.h>

#include "ekf_core.h"
#if defined(__clang__)
/* no fused multiply-add where the C says a * b + c (clang fuses by default on aarch64): the
 * products below say where a fused one is meant */
#pragma STDC FP_CONTRACT OFF
#endif
#include "ekf_gen.h"

#define NS EKF_N
#define MAXM 2                                   /* rows of one update */
enum { ROW_LENGTH, ROW_TEMPERATURE, ROW_RESISTANCE, ROW_LOAD_PRIOR };

/* Python's min(a, b) and max(a, b): the first argument unless the second is strictly smaller
 * (larger) */
static double pymin(double a, double b) { return b < a ? b : a; }
static double pymax(double a, double b) { return b > a ? b : a; }

/* Python's x ** 2 of a float: CPython's float power calls the C library's pow, which need not
 * be x * x to the last bit (glibc's is within 0.52 ulp); the exponent is read through a
 * volatile so that the compiler does not fold pow(x, 2.0) into x * x */
static double pysq(double x) {
    volatile double two = 2.0;
    return pow(x, two);
}

/* numpy.clip of a float: min(max(x, lo), hi) with a NaN x kept */
static double npclip(double x, double lo, double hi) {
    double m = isnan(x) ? x : (x > lo ? x : lo);
    return isnan(m) ? m : (m < hi ? m : hi);
}

/* Python's math.hypot(a, b): the scaled, compensated sum of squares with one correction
 * step (correctly rounded where the C library's hypot may differ by an ulp) */
static double py_hypot(double a, double b) {
    double v[2] = {fabs(a), fabs(b)};
    if (isinf(v[0]) || isinf(v[1])) return INFINITY;
    if (isnan(v[0]) || isnan(v[1])) return NAN;
    double mx = pymax(v[0], v[1]);
    if (mx == 0.0) return mx;
    int e;
    frexp(mx, &e);
    if (e < -1023) return DBL_MIN * py_hypot(v[0] / DBL_MIN, v[1] / DBL_MIN);
    double scale = ldexp(1.0, -e), csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    for (int i = 0; i < 2; i++) {
        double x = v[i] * scale;
        double hi = x * x, lo = fma(x, x, -hi);          /* exact square */
        double t = csum + hi, r = (csum - t) + hi;       /* exact sum */
        csum = t;
        frac1 += lo;
        frac2 += r;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    double hi = -h * h, lo = fma(-h, h, -hi);
    double t = csum + hi, r = (csum - t) + hi;
    csum = t;
    frac1 += lo;
    frac2 += r;
    double x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);
    return h / scale;
}

typedef int (*gen_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

/* one generated function: scalar arguments in[], results into the pointers out[] */
static void call(gen_fn f, const double *in, int n_in, double *const *out, int n_out) {
    casadi_int iw[EKF_SZ_IW];
    double w[EKF_SZ_W];
    const double *arg[EKF_SZ_ARG];
    double *res[EKF_SZ_RES];
    for (int i = 0; i < n_in; i++) arg[i] = &in[i];
    for (int i = 0; i < n_out; i++) res[i] = out[i];
    f(arg, res, iw, w, 0);
}

/* the contraction y [1] and its slopes H = (dc/dT, dc/dF) at (T, F) */
static void h_eval(double T, double F, double *y, double H[2]) {
    double in[2] = {T, F};
    double *out[2] = {y, H};
    call(ekf_h, in, 2, out, 2);
}

#if EKF_USE_RESISTANCE
/* the resistance R [Ohm] and its slopes H = (dR/dT, dR/dF) at (T, F) */
static void hr_eval(double T, double F, double *y, double H[2]) {
    double in[2] = {T, F};
    double *out[2] = {y, H};
    call(ekf_h_resistance, in, 2, out, 2);
}
#endif

/* innovation_gate: g = (sqrt(w), r0, nis, run_next, rejected) */
static void gate_eval(double r, double S, double run, double g[5]) {
    double in[6] = {r, S, run, EKF_GATE_SIGMA, EKF_HUBER_K, EKF_GATE_PERSIST};
    double *out[5] = {&g[0], &g[1], &g[2], &g[3], &g[4]};
    call(ekf_gate, in, 6, out, 5);
}

#if EKF_NEXTRA > 0
#define NTH (1 + EKF_NEXTRA)                     /* thermal states: core, extras */
/* the matrix exponential of X (n x n, row-major, n <= NTH + 2) into E: scaling and squaring
 * with the degree-13 Pade approximant (Higham, SIAM J. Matrix Anal. Appl. 26 (2005)
 * 1179-1193), as scipy.linalg.expm to rounding (the estimator's ThermalModel.step) */
#define XN (NTH + 2)
static void lu_solve(double *A, double *B, int n) {   /* A X = B, X into B (n x n) */
    int piv[XN];
    for (int k = 0; k < n; k++) {
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > fabs(A[p * n + k])) p = i;
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t;
                t = B[k * n + j]; B[k * n + j] = B[p * n + j]; B[p * n + j] = t;
            }
        for (int i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            A[i * n + k] = l;
            for (int j = k + 1; j < n; j++) A[i * n + j] -= l * A[k * n + j];
            for (int j = 0; j < n; j++) B[i * n + j] -= l * B[k * n + j];
        }
    }
    (void)piv;
    for (int k = n - 1; k >= 0; k--)
        for (int j = 0; j < n; j++) {
            double s = B[k * n + j];
            for (int l = k + 1; l < n; l++) s -= A[k * n + l] * B[l * n + j];
            B[k * n + j] = s / A[k * n + k];
        }
}

static void mm(const double *A, const double *B, double *C, int n) {
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int l = 0; l < n; l++) s += A[i * n + l] * B[l * n + j];
            C[i * n + j] = s;
        }
}

static void expm(const double *X, double *E, int n) {
    static const double b[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                                 960960.0, 16380.0, 182.0, 1.0};
    double A[XN * XN], A2[XN * XN], A4[XN * XN], A6[XN * XN], T1[XN * XN], T2[XN * XN];
    double U[XN * XN], V[XN * XN];
    double norm = 0.0;
    for (int j = 0; j < n; j++) {
        double c = 0.0;
        for (int i = 0; i < n; i++) c += fabs(X[i * n + j]);
        norm = pymax(norm, c);
    }
    int s = 0;
    if (norm > 5.371920351148152) s = (int)ceil(log2(norm / 5.371920351148152));
    double scale = ldexp(1.0, -s);
    for (int i = 0; i < n * n; i++) A[i] = X[i] * scale;
    mm(A, A, A2, n);
    mm(A2, A2, A4, n);
    mm(A4, A2, A6, n);
    for (int i = 0; i < n * n; i++) T1[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
    mm(A6, T1, T2, n);
    for (int i = 0; i < n * n; i++)
        T2[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i] + (i % (n + 1) == 0 ? b[1] : 0.0);
    mm(A, T2, U, n);
    for (int i = 0; i < n * n; i++) T1[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
    mm(A6, T1, V, n);
    for (int i = 0; i < n * n; i++)
        V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i] + (i % (n + 1) == 0 ? b[0] : 0.0);
    for (int i = 0; i < n * n; i++) {
        T1[i] = V[i] - U[i];
        E[i] = V[i] + U[i];
    }
    lu_solve(T1, E, n);
    for (int k = 0; k < s; k++) {
        mm(E, E, T1, n);
        memcpy(E, T1, sizeof(double) * (size_t)(n * n));
    }
}
#endif

/* EKF._step_jac: x one sample on with power [W] at Ta [K] (in place), its Jacobian Fm
 * (NS x NS); returns the core's change [K] */
static double step_jac(double *x, double power, double Ta, double *Fm) {
#if EKF_NCORE == 3
    double d = x[2];
#else
    double d = 0.0;
#endif
    for (int i = 0; i < NS * NS; i++) Fm[i] = 0.0;
    for (int i = 0; i < NS; i++) Fm[i * NS + i] = 1.0;
#if EKF_NEXTRA == 0
    double Tn, a, b;
    double in[3] = {x[0], power + d, Ta};
    double *out[3] = {&Tn, &a, &b};
    call(ekf_f, in, 3, out, 3);
    double dT = Tn - x[0];
    x[0] = Tn;
    Fm[0] = a;
#if EKF_NCORE == 3
    Fm[2] = b;
#endif
    (void)b;
    return dT;
#else
    /* ThermalModel.step: the thermal states (core, then the extras after the core states)
     * by the exponential of [[J, f, B], [0, 0, 0]] dt */
    int th[NTH];
    double z[NTH], f[NTH], J[NTH * NTH], B[NTH], M[XN * XN] = {0}, E[XN * XN];
    th[0] = 0;
    for (int i = 1; i < NTH; i++) th[i] = EKF_NCORE - 1 + i;
    for (int i = 0; i < NTH; i++) z[i] = x[th[i]];
    {
        casadi_int iw[EKF_SZ_IW];
        double w[EKF_SZ_W], Pd = power + d;
        const double *arg[EKF_SZ_ARG];
        double *res[EKF_SZ_RES];
        arg[0] = z;
        arg[1] = &Pd;
        arg[2] = &Ta;
        res[0] = f;
        res[1] = J;                          /* column-major */
        res[2] = B;
        ekf_thermal_f(arg, res, iw, w, 0);
    }
    for (int i = 0; i < NTH; i++) {
        for (int j = 0; j < NTH; j++) M[i * XN + j] = J[j * NTH + i] * EKF_DT;
        M[i * XN + NTH] = f[i] * EKF_DT;
        M[i * XN + NTH + 1] = B[i] * EKF_DT;
    }
    expm(M, E, XN);
    double dT = z[0] + E[NTH] - x[0];
    for (int i = 0; i < NTH; i++) {
        x[th[i]] = z[i] + E[i * XN + NTH];
        for (int j = 0; j < NTH; j++) Fm[th[i] * NS + th[j]] = E[i * XN + j];
#if EKF_NCORE == 3
        Fm[th[i] * NS + 2] = E[i * XN + NTH + 1];
#endif
    }
    return dT;
#endif
}

/* Small dense products, row-major, summed in the order of the inner index as NumPy's
 * OpenBLAS forms them (so that the C filter gives the Python one's numbers, not only to
 * rounding): a general product (two rows or more and two columns or more: gemm) by fused
 * multiply-adds, s = fma(a_l, b_l, s); a product with one row or one column (gemv, dot) by
 * plain products and sums. */
static void matmul(const double *A, const double *B, double *C, int m, int k, int n) {
    int fused = m > 1 && n > 1;
    for (int i = 0; i < m; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) {
                if (fused) s = fma(A[i * k + l], B[l * n + j], s);
                else s += A[i * k + l] * B[l * n + j];
            }
            C[i * n + j] = s;
        }
}

/* C = A B^T (A m x k, B n x k), as matmul */
static void matmul_t(const double *A, const double *B, double *C, int m, int k, int n) {
    int fused = m > 1 && n > 1;
    for (int i = 0; i < m; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int l = 0; l < k; l++) {
                if (fused) s = fma(A[i * k + l], B[j * k + l], s);
                else s += A[i * k + l] * B[j * k + l];
            }
            C[i * n + j] = s;
        }
}

/* h P h for a row h of NS entries: (h @ P) @ h */
static double quad(const double *h, const double *P) {
    double v[NS];
    for (int j = 0; j < NS; j++) {
        double s = 0.0;
        for (int l = 0; l < NS; l++) s += h[l] * P[l * NS + j];
        v[j] = s;
    }
    double s = 0.0;
    for (int j = 0; j < NS; j++) s += v[j] * h[j];
    return s;
}

/* X = S^-1 B for S m x m (m = 1, 2), B m x NS: LU with partial pivoting (getrf: the pivot
 * column scaled by the pivot's reciprocal), then the triangular solves (getrs/trsm: divisions
 * as products with the diagonal's reciprocal) */
static void solve(const double *S, const double *B, double *X, int m) {
    if (m == 1) {
        double inv = 1.0 / S[0];
        for (int j = 0; j < NS; j++) X[j] = B[j] * inv;
        return;
    }
    int p = fabs(S[2]) > fabs(S[0]);              /* the first of the largest |column 0| */
    double a00 = p ? S[2] : S[0], a01 = p ? S[3] : S[1];
    double a10 = p ? S[0] : S[2], a11 = p ? S[1] : S[3];
    double l10 = a10 * (1.0 / a00);
    double u11 = a11 - l10 * a01;
    double i00 = 1.0 / a00, i11 = 1.0 / u11;
    for (int j = 0; j < NS; j++) {
        double b0 = p ? B[NS + j] : B[j], b1 = p ? B[j] : B[NS + j];
        double y1 = b1 - b0 * l10;
        double x1 = y1 * i11;
        double x0 = (b0 - x1 * a01) * i00;
        X[j] = x0;
        X[NS + j] = x1;
    }
}

/* EKF._clip */
static void clip_state(double *x) {
    x[0] = npclip(x[0], EKF_T_MIN, EKF_T_MAX);
    x[1] = npclip(x[1], EKF_F_MIN, EKF_F_MAX);
#if EKF_NCORE == 3
    x[2] = npclip(x[2], -EKF_D_MAX, EKF_D_MAX);
#endif
    for (int i = EKF_NCORE; i < NS; i++) x[i] = npclip(x[i], EKF_T_MIN, EKF_T_MAX);
}

/* EKF._rows: the iterated update's innovations y - h(xi) - H (x0 - xi) and rows H (m x NS)
 * linearised at xi */
static void rows(const tcpm_ekf *e, const double *xi, const double *x0, const int *types,
                 int m, const double *meas, double *res, double *H) {
    (void)e;
    for (int i = 0; i < m; i++) {
        double *h = H + i * NS;
        for (int j = 0; j < NS; j++) h[j] = 0.0;
#if EKF_DELAY > 0
        if (types[i] == ROW_LENGTH && EKF_FRAC > 0 && e->in_count == EKF_DELAY) {
            /* the length was taken EKF_FRAC of a sample after the state's time: the
             * prediction interpolated between this sample's output and the next one's */
            double xb[NS], Fm[NS * NS], ya, yb, Ha[2], Hb[2], ha[NS] = {0}, hb[NS] = {0};
            memcpy(xb, xi, sizeof xb);
            step_jac(xb, e->in_p[e->in_head], e->in_ta[e->in_head], Fm);
            h_eval(xi[0], pymax(xi[1], 0.0), &ya, Ha);
            h_eval(xb[0], pymax(xb[1], 0.0), &yb, Hb);
            double a = EKF_FRAC;
            ha[0] = Ha[0];
            ha[1] = Ha[1];
            hb[0] = Hb[0];
            hb[1] = Hb[1];
            for (int j = 0; j < NS; j++) {       /* Hb @ Fm (a row times a matrix: plain) */
                double sum = 0.0;
                for (int l = 0; l < NS; l++) sum += hb[l] * Fm[l * NS + j];
                h[j] = (1.0 - a) * ha[j] + a * sum;
            }
            double dot = 0.0;
            for (int j = 0; j < NS; j++) dot += h[j] * (x0[j] - xi[j]);
            res[i] = meas[i] - ((1.0 - a) * ya + a * yb) - dot;
            continue;
        }
#endif
        if (types[i] == ROW_LENGTH || types[i] == ROW_RESISTANCE) {
            double y, Hh[2];
#if EKF_USE_RESISTANCE
            if (types[i] == ROW_RESISTANCE) hr_eval(xi[0], pymax(xi[1], 0.0), &y, Hh);
            else
#endif
            h_eval(xi[0], pymax(xi[1], 0.0), &y, Hh);
            h[0] = Hh[0];
            h[1] = Hh[1];
            double dot = 0.0;
            for (int j = 0; j < NS; j++) dot += h[j] * (x0[j] - xi[j]);
            res[i] = meas[i] - y - dot;
        } else if (types[i] == ROW_LOAD_PRIOR) {
            h[1] = 1.0;
            res[i] = meas[i] - xi[1] - (x0[1] - xi[1]);
        } else {                                  /* the thermometer's node */
            h[EKF_I_SENSOR] = 1.0;
            res[i] = meas[i] - xi[EKF_I_SENSOR] - (x0[EKF_I_SENSOR] - xi[EKF_I_SENSOR]);
        }
    }
}

/* ------------------------------------------------------------------ innovation monitor */
static int monitor_has(const tcpm_ekf *e, int ch) {
    for (int i = 0; i < e->m_n; i++)
        if (e->m_order[i] == ch) return 1;
    return 0;
}

#if EKF_MONITOR
/* InnovationMonitor.add for one channel: v = nu / sqrt(S), raw = nu */
static void monitor_add(tcpm_ekf *e, int ch, double v, double raw, int excluded) {
    if (!monitor_has(e, ch)) e->m_order[e->m_n++] = ch;
    if (!excluded && isfinite(v)) {
        int n = EKF_WINDOW;
        if (e->w_count[ch] < n) {
            int i = (e->w_head[ch] + e->w_count[ch]) % n;
            e->win[ch][i] = pysq(v);
            e->raw[ch][i] = pysq(raw);
            e->w_count[ch]++;
        } else {
            e->win[ch][e->w_head[ch]] = pysq(v);
            e->raw[ch][e->w_head[ch]] = pysq(raw);
            e->w_head[ch] = (e->w_head[ch] + 1) % n;
        }
    }
    if (e->w_count[ch] == EKF_WINDOW) {
        double s = 0.0;
        for (int i = 0; i < EKF_WINDOW; i++) s += e->win[ch][(e->w_head[ch] + i) % EKF_WINDOW];
        e->mean[ch] = s / EKF_WINDOW;
    } else {
        e->mean[ch] = 0.0;
    }
}

#endif

static int monitor_consistent(const tcpm_ekf *e) {
    for (int i = 0; i < e->m_n; i++)
        if (!(e->mean[e->m_order[i]] <= EKF_THRESHOLD)) return 0;
    return 1;
}

static double monitor_ratio(const tcpm_ekf *e) {
    if (e->m_n == 0) return 0.0;
    double r = e->mean[e->m_order[0]];
    for (int i = 1; i < e->m_n; i++) r = pymax(r, e->mean[e->m_order[i]]);
    return r;
}

static double monitor_rms(const tcpm_ekf *e, int ch) {
    int c = e->w_count[ch];
    if (c == 0) return NAN;
    double s = 0.0;
    for (int i = 0; i < c; i++) s += e->raw[ch][(e->w_head[ch] + i) % EKF_WINDOW];
    return sqrt(s / c);
}

/* EKF.inconsistency_temperature */
static double inconsistency_temperature(const tcpm_ekf *e, double T, double F) {
    double out = 0.0;
    for (int ch = 0; ch < EKF_NCH; ch++) {
        if (e->mean[ch] <= EKF_THRESHOLD) continue;
        double r = monitor_rms(e, ch);
        if (ch == EKF_CH_LENGTH) {
            double y, H[2];
            h_eval(T, pymax(F, 0.0), &y, H);
            r = r / pymax(fabs(H[0]), 1e-6);
        }
#if EKF_USE_RESISTANCE
        else if (ch == EKF_CH_RESISTANCE) {
            double y, H[2];
            hr_eval(T, pymax(F, 0.0), &y, H);
            r = r / pymax(fabs(H[0]), 1e-12);
        }
#endif
        if (isfinite(r)) out = pymax(out, r);
    }
    return out;
}

/* ------------------------------------------------------------------ time update */
/* EKF._propagate: one sample with power [W] at ambient Ta [K] */
static void propagate(double *x, double *P, double power, double Ta) {
    double Fm[NS * NS];
    double dT = step_jac(x, power, Ta, Fm);
    double qT = py_hypot(EKF_Q_T, EKF_Q_T_REL * fabs(dT));
    double Q[NS * NS] = {0};
    Q[0] = pysq(qT);
    Q[NS + 1] = EKF_Q_F2;
#if EKF_NCORE == 3
    Q[2 * NS + 2] = EKF_Q_D2;
#endif
    for (int i = EKF_NCORE; i < NS; i++) Q[i * NS + i] = pysq(EKF_Q_T);
    double FP[NS * NS], FPF[NS * NS];
    matmul(Fm, P, FP, NS, NS, NS);
    matmul_t(FP, Fm, FPF, NS, NS, NS);
    for (int i = 0; i < NS * NS; i++) P[i] = FPF[i] + Q[i];
}

/* EKF._bring_forward: the estimate now, the state of the latest measurement's time brought
 * forward with the powers stored since (a told delay; without one, the state itself) */
static void bring_forward(tcpm_ekf *e) {
    memcpy(e->now_x, e->x, sizeof e->x);
    memcpy(e->now_P, e->P, sizeof e->P);
#if EKF_DELAY > 0
    for (int i = 0; i < e->in_count; i++) {
        int j = (e->in_head + i) % EKF_DELAY_N;
        propagate(e->now_x, e->now_P, e->in_p[j], e->in_ta[j]);
    }
#endif
}

void tcpm_ekf_predict(tcpm_ekf *e, double power, double T_amb) {
    if (e->p_count < EKF_P_RECENT_N) {
        e->p_recent[(e->p_head + e->p_count) % EKF_P_RECENT_N] = power;
        e->p_count++;
    } else {
        e->p_recent[e->p_head] = power;
        e->p_head = (e->p_head + 1) % EKF_P_RECENT_N;
    }
#if EKF_DELAY > 0
    /* the state of the latest measurement's time moves on once the delay's worth of powers
     * is stored */
    e->in_p[(e->in_head + e->in_count) % EKF_DELAY_N] = power;
    e->in_ta[(e->in_head + e->in_count) % EKF_DELAY_N] = T_amb;
    e->in_count++;
    if (e->in_count > EKF_DELAY) {
        double pw = e->in_p[e->in_head], ta = e->in_ta[e->in_head];
        e->in_head = (e->in_head + 1) % EKF_DELAY_N;
        e->in_count--;
        propagate(e->x, e->P, pw, ta);
        if (e->tentative) propagate(e->t_x, e->t_P, pw, ta);
    }
#else
    propagate(e->x, e->P, power, T_amb);
    if (e->tentative) propagate(e->t_x, e->t_P, power, T_amb);
#endif
    bring_forward(e);
}

/* ------------------------------------------------------------------ measurement update */
/* EKF._jump_possible: the contraction moved since the previous accepted sample by more than a
 * sample's heating or cooling can move it */
static int jump_possible(const tcpm_ekf *e, double yc, const double *x0) {
    if (!e->have_y_prev) return 1;
    double std_T = sqrt(pymax(e->P[0], 0.0));
    double T_hi = pymin(x0[0] + 3.0 * std_T + 5.0, EKF_T_MAX);
    double P_hi = 0.0;
    if (e->p_count > 0) {
        P_hi = e->p_recent[e->p_head];
        for (int i = 1; i < e->p_count; i++)
            P_hi = pymax(P_hi, e->p_recent[(e->p_head + i) % EKF_P_RECENT_N]);
    }
#if EKF_NCORE == 3
    double d = fabs(x0[2]);
#else
    double d = 0.0;
#endif
    int age = e->k - e->y_prev_k;
    if (age < 1) age = 1;
    double dT_max = (double)age * EKF_DT / EKF_C
        * (P_hi + d + EKF_G * pymax(T_hi - e->T_amb, 0.0) + 3.0 * std_T * EKF_G);
    double y, H[2];
    h_eval(T_hi, pymax(x0[1], 0.0), &y, H);
    double slope = fabs(H[0]);
    return fabs(yc - e->y_prev) > slope * dT_max + EKF_JUMP_NOISE;
}

/* the normalised innovation squared of contraction yc at (x, P) */
static double jump_nis(const double *x, const double *P, double yc, double r_var) {
    double y, Hh[2], h[NS] = {0};
    h_eval(x[0], pymax(x[1], 0.0), &y, Hh);
    h[0] = Hh[0];
    h[1] = Hh[1];
    return pysq(yc - y) / (quad(h, P) + r_var);
}

/* EKF._confirm_jump: keep the tentative jump if this contraction fits it better, else undo it
 * (the jump was an outlier) */
static void confirm_jump(tcpm_ekf *e, double yc, double r_var) {
    e->tentative = 0;
    if (jump_nis(e->t_x, e->t_P, yc, r_var) < jump_nis(e->x, e->P, yc, r_var)) {
        memcpy(e->x, e->t_x, sizeof e->x);
        memcpy(e->P, e->t_P, sizeof e->P);
        e->have_y_prev = e->t_have_y_prev;
        e->y_prev = e->t_y_prev;
        e->y_prev_k = e->t_y_prev_k;
        e->F_ref_at = e->t_F_ref_at;
        e->jumps--;
        e->outliers[EKF_CH_LENGTH]++;
    }
}

/* EKF._length_temperature: the temperature at which the model's contraction under F_ref is
 * yc (Newton from T) */
static double length_temperature(const tcpm_ekf *e, double yc, double T) {
    for (int it = 0; it < 4; it++) {
        double y, H[2];
        h_eval(T, e->F_ref, &y, H);
        double slope = H[0];
        if (!(slope > 1e-9)) break;
        T = npclip(T - (y - yc) / slope, EKF_T_MIN, EKF_T_MAX);
    }
    return T;
}

void tcpm_ekf_update(tcpm_ekf *e, double length, double T_meas, double R_meas,
                     tcpm_estimate *out) {
    (void)R_meas;
    (void)T_meas;
    e->k += 1;
    int types[MAXM + 1], ch[MAXM + 1], m0 = 0;
    double meas[MAXM + 1], Rn[MAXM + 1], Rv[MAXM + 1];
    int have_y = isfinite(length);
    double yc = 0.0;
    if (have_y) {
        yc = (EKF_L0 - length) / EKF_L0;
        types[m0] = ROW_LENGTH;
        ch[m0] = EKF_CH_LENGTH;
        meas[m0] = yc;
        Rn[m0] = EKF_R_LENGTH;
        m0++;
    }
#if EKF_USE_TEMPERATURE
    if (isfinite(T_meas)) {
        types[m0] = ROW_TEMPERATURE;
        ch[m0] = EKF_CH_TEMPERATURE;
        meas[m0] = T_meas;
        Rn[m0] = EKF_R_TEMPERATURE;
        m0++;
    }
#endif
#if EKF_USE_RESISTANCE
    if (isfinite(R_meas)) {
#if EKF_CALIBRATE_R_REF
        if (!e->have_R_cal) {
            /* at rest at the start temperature: the model's R_ref scaled to the measured R */
            double Rp, H[2];
            hr_eval(e->x[0], pymax(e->x[1], 0.0), &Rp, H);
            e->R_cal = R_meas / Rp;
            e->have_R_cal = 1;
        }
#endif
        if (e->have_R_cal) R_meas = R_meas / e->R_cal;
        types[m0] = ROW_RESISTANCE;
        ch[m0] = EKF_CH_RESISTANCE;
        meas[m0] = R_meas;
        Rn[m0] = EKF_R_RESISTANCE;
        m0++;
    }
#endif
#if EKF_DELAY > 0
    /* the temperature (or resistance) held back by the length's delay: the sample of
     * EKF_DELAY samples ago (none until the buffer is full) */
    {
        double tv = NAN, rv = NAN;
        int have_len = m0 > 0 && types[0] == ROW_LENGTH;
        for (int i = have_len; i < m0; i++) {
            if (types[i] == ROW_TEMPERATURE) tv = meas[i];
            if (types[i] == ROW_RESISTANCE) rv = meas[i];
        }
        m0 = have_len;
        int j = (e->tb_head + e->tb_count) % EKF_TBUF_N;
        if (e->tb_count < EKF_TBUF_N) {
            e->tb_count++;
        } else {
            e->tb_head = (e->tb_head + 1) % EKF_TBUF_N;
        }
        e->tb_T[j] = tv;
        e->tb_R[j] = rv;
        if (e->tb_count > EKF_DELAY) {
            tv = e->tb_T[e->tb_head];
            rv = e->tb_R[e->tb_head];
#if EKF_USE_TEMPERATURE
            if (isfinite(tv)) {
                types[m0] = ROW_TEMPERATURE;
                ch[m0] = EKF_CH_TEMPERATURE;
                meas[m0] = tv;
                Rn[m0] = EKF_R_TEMPERATURE;
                m0++;
            }
#endif
#if EKF_USE_RESISTANCE
            if (isfinite(rv)) {
                types[m0] = ROW_RESISTANCE;
                ch[m0] = EKF_CH_RESISTANCE;
                meas[m0] = rv;
                Rn[m0] = EKF_R_RESISTANCE;
                m0++;
            }
#endif
        }
    }
#endif
    if (m0 == 0) {
        bring_forward(e);
        tcpm_ekf_estimate(e, out);
        return;
    }
    for (int i = 0; i < m0; i++) Rv[i] = Rn[i] * e->R_scale[ch[i]];
    if (e->tentative && have_y) confirm_jump(e, yc, Rv[0]);
    double x0[NS];
    memcpy(x0, e->x, sizeof x0);
    /* the prior innovations and their variances (nominal noise: the monitor; adapted: the
     * gate) */
    double res0[MAXM + 1], H0[(MAXM + 1) * NS], HP0[(MAXM + 1) * NS], PH[(MAXM + 1) * (MAXM + 1)];
    rows(e, x0, x0, types, m0, meas, res0, H0);
    matmul(H0, e->P, HP0, m0, NS, NS);
    matmul_t(HP0, H0, PH, m0, NS, m0);
    double S_nom[MAXM + 1], S_gate[MAXM + 1], sw[MAXM + 1];
    int rejected[EKF_NCH] = {0}, jumped = 0;
    for (int i = 0; i < m0; i++) {
        S_nom[i] = PH[i * m0 + i] + Rn[i];
        S_gate[i] = PH[i * m0 + i] + Rv[i];
    }
    for (int i = 0; i < m0; i++) {
        int c = ch[i];
        double g[5];
        gate_eval(res0[i], S_gate[i], e->run[c], g);
        double w = g[0], run = g[3];
        int rej = g[4] != 0.0;
        e->run[c] = run;
        int persistent = EKF_GATE_SIGMA > 0 && fabs(run) >= EKF_GATE_PERSIST;
        if (types[i] == ROW_LENGTH && EKF_JUMP_SIGMA > 0
            && fabs(res0[i]) > EKF_JUMP_SIGMA * sqrt(S_gate[i]) && jump_possible(e, yc, x0)) {
            /* an innovation no thermal change explains: a load jump, or an outlier; taken as
             * a jump now and confirmed (or undone) by the next sample */
            memcpy(e->t_x, e->x, sizeof e->x);
            memcpy(e->t_P, e->P, sizeof e->P);
            e->t_have_y_prev = e->have_y_prev;
            e->t_y_prev = e->y_prev;
            e->t_y_prev_k = e->y_prev_k;
            e->t_F_ref_at = e->F_ref_at;
            e->tentative = 1;
            e->P[NS + 1] += EKF_JUMP_F2;
            e->jumps++;
            jumped = 1;
            double S_j = quad(H0 + i * NS, e->P) + Rv[i];
            gate_eval(res0[i], S_j, 0.0, g);
            w = g[0];
            rej = g[4] != 0.0;
            e->run[c] = 0.0;
        }
        if (persistent && run == copysign(EKF_GATE_PERSIST, run))
            e->outliers[c] -= EKF_GATE_PERSIST_INT - 1;   /* the run was no outliers after all */
        if (rej) e->outliers[c] += 1;
        rejected[c] = rej;
        sw[i] = w;
    }
#if EKF_MONITOR
    for (int i = 0; i < m0; i++)
        monitor_add(e, ch[i], rejected[ch[i]] ? NAN : res0[i] / sqrt(S_nom[i]), res0[i], jumped);
#endif
    int m = m0;
    if (EKF_LOAD_PRIOR_SIGMA > 0 && m0 == 1 && types[0] == ROW_LENGTH && e->F_ref_measured
        && !(e->F_ref_at >= e->k) && !jumped) {
        /* length only: the load prior holds the direction the length cannot see */
        types[m] = ROW_LOAD_PRIOR;
        meas[m] = e->F_ref;
        sw[m] = 1.0;
        Rv[m] = EKF_LOAD_PRIOR_R;
        m++;
    }
    double R[MAXM * MAXM] = {0};
    for (int i = 0; i < m; i++) R[i * m + i] = Rv[i];
    /* the iterated update (Gauss-Newton on the measurement equation) */
    double xi[NS], xn[NS], K[NS * MAXM], Hm[MAXM * NS], res[MAXM];
    memcpy(xi, x0, sizeof xi);
    for (int it = 0; it < EKF_ITERATIONS; it++) {
        rows(e, xi, x0, types, m, meas, res, Hm);
        for (int i = 0; i < m; i++) {
            res[i] = res[i] * sw[i];
            for (int j = 0; j < NS; j++) Hm[i * NS + j] = Hm[i * NS + j] * sw[i];
        }
        double HP[MAXM * NS], S[MAXM * MAXM], X[MAXM * NS];
        matmul(Hm, e->P, HP, m, NS, NS);
        matmul_t(HP, Hm, S, m, NS, m);
        for (int i = 0; i < m * m; i++) S[i] = S[i] + R[i];
        solve(S, HP, X, m);
        for (int j = 0; j < NS; j++)
            for (int i = 0; i < m; i++) K[j * m + i] = X[i * NS + j];
        for (int j = 0; j < NS; j++) {
            double s = 0.0;
            for (int i = 0; i < m; i++) s += K[j * m + i] * res[i];
            xn[j] = x0[j] + s;
        }
        clip_state(xn);
        int done = fabs(xn[0] - xi[0]) <= 1e-4 && fabs(xn[1] - xi[1]) <= 1e-6;
        memcpy(xi, xn, sizeof xi);
        if (done) break;
    }
    memcpy(e->x, xi, sizeof xi);
    /* Joseph form: (I - K H) P (I - K H)^T + K R K^T */
    double IKH[NS * NS], A1[NS * NS], A[NS * NS], KR[NS * MAXM], B[NS * NS];
    matmul(K, Hm, IKH, NS, m, NS);
    for (int i = 0; i < NS; i++)
        for (int j = 0; j < NS; j++)
            IKH[i * NS + j] = (i == j ? 1.0 : 0.0) - IKH[i * NS + j];
    matmul(IKH, e->P, A1, NS, NS, NS);
    matmul_t(A1, IKH, A, NS, NS, NS);
    matmul(K, R, KR, NS, m, m);
    matmul_t(KR, K, B, NS, m, NS);
    for (int i = 0; i < NS * NS; i++) e->P[i] = A[i] + B[i];
    if (have_y && !rejected[EKF_CH_LENGTH]) {
        e->have_y_prev = 1;
        e->y_prev = yc;
        e->y_prev_k = e->k;
    }
#if EKF_ADAPT_NOISE
    /* covariance matching while inconsistent (EKF._adapt) */
    for (int i = 0; i < m0; i++) {
        int c = ch[i];
        double mm = e->mean[c];
        double target = mm > EKF_THRESHOLD ? pymin(mm, EKF_NOISE_SCALE_MAX) : 1.0;
        e->R_scale[c] = pymax(target, 1.0 + (e->R_scale[c] - 1.0) * EKF_DECAY);
    }
#endif
    if (!monitor_consistent(e) && EKF_CROSS_CHECK) e->wary = 1;
    if (jumped) {
        e->F_ref_at = e->k + EKF_REF_SETTLE;
    } else if (e->k == e->F_ref_at) {
        e->F_ref = e->x[1];
        e->F_ref_measured = 1;
    }
    e->cross = 0.0;
    if (have_y) e->cross = length_temperature(e, yc, e->x[0]) - e->x[0];
    bring_forward(e);
    tcpm_ekf_estimate(e, out);
}

/* ------------------------------------------------------------------ state */
void tcpm_ekf_reset(tcpm_ekf *e, double T0, double F0) {
    memset(e, 0, sizeof *e);
    e->x[0] = T0;
    e->x[1] = F0;
    e->P[0] = EKF_P0_T2;
    e->P[NS + 1] = EKF_P0_F2;
#if EKF_NCORE == 3
    e->x[2] = 0.0;
    e->P[2 * NS + 2] = EKF_P0_D2;
#endif
    /* every thermal state starts at the same (unknown) T: fully correlated */
    for (int i = EKF_NCORE; i < NS; i++) {
        e->x[i] = T0;
        e->P[i * NS + i] = EKF_P0_T2;
        e->P[i * NS] = e->P[i] = EKF_P0_T2;
        for (int j = EKF_NCORE; j < NS; j++) e->P[i * NS + j] = EKF_P0_T2;
    }
    for (int c = 0; c < EKF_NCH; c++) e->R_scale[c] = 1.0;
    e->F_ref = F0;
    e->F_ref_at = -1;
    e->T_amb = EKF_T_AMB;
    bring_forward(e);
}

void tcpm_ekf_estimate(const tcpm_ekf *e, tcpm_estimate *o) {
    const double *x = e->now_x, *P = e->now_P;
    o->T = x[0];
    o->F = x[1];
    o->std_T = sqrt(P[0]);
    o->std_F = sqrt(P[NS + 1]);
    /* the thermal nodes (core, then a surface node) and d: what the MPC predicts from */
    int idx[EKF_NZ + 1];
    idx[0] = 0;
    for (int i = 1; i < EKF_NZ; i++) idx[i] = EKF_NCORE - 1 + i;
    for (int i = 0; i < EKF_NZ; i++) o->z[i] = x[idx[i]];
#if EKF_NCORE == 3
    o->d = x[2];
    o->std_d = sqrt(P[2 * NS + 2]);
    idx[EKF_NZ] = 2;
    for (int i = 0; i <= EKF_NZ; i++)
        for (int j = 0; j <= EKF_NZ; j++) o->cov_zd[i * (EKF_NZ + 1) + j] = P[idx[i] * NS + idx[j]];
#else
    o->d = 0.0;
    o->std_d = 0.0;
    for (int i = 0; i <= EKF_NZ; i++)
        for (int j = 0; j <= EKF_NZ; j++)
            o->cov_zd[i * (EKF_NZ + 1) + j] =
                (i < EKF_NZ && j < EKF_NZ) ? P[idx[i] * NS + idx[j]] : 0.0;
#endif
    o->consistent = monitor_consistent(e);
    o->inconsistency = monitor_ratio(e);
    o->inconsistency_K = inconsistency_temperature(e, x[0], x[1]);
    o->wary = e->wary;
    o->length_temperature_excess = e->cross;
    o->jumps = e->jumps;
    o->outliers_length = e->outliers[EKF_CH_LENGTH];
    o->outliers_temperature = e->outliers[EKF_CH_TEMPERATURE];
    o->outliers_resistance = e->outliers[EKF_CH_RESISTANCE];
}

static int finite_all(const double *v, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

int tcpm_ekf_check(const tcpm_ekf *e) {
    if (!finite_all(e->x, NS) || !finite_all(e->P, NS * NS)) return 1;
    if (!finite_all(e->now_x, NS) || !finite_all(e->now_P, NS * NS)) return 1;
    if (e->in_count < 0 || e->in_count > EKF_DELAY || e->in_head < 0
        || e->in_head >= EKF_DELAY_N || e->tb_count < 0 || e->tb_count > EKF_TBUF_N
        || e->tb_head < 0 || e->tb_head >= EKF_TBUF_N) return 11;
    for (int i = 0; i < e->in_count; i++) {
        int j = (e->in_head + i) % EKF_DELAY_N;
        if (!isfinite(e->in_p[j]) || !isfinite(e->in_ta[j])) return 11;
    }
    if (e->k < 0 || e->jumps < 0 || e->y_prev_k < 0 || e->y_prev_k > e->k) return 2;
    if (!finite_all(e->run, EKF_NCH) || !finite_all(e->R_scale, EKF_NCH)) return 3;
    for (int c = 0; c < EKF_NCH; c++)
        if (!(e->R_scale[c] >= 1.0) || e->w_count[c] < 0 || e->w_count[c] > EKF_WINDOW
            || e->w_head[c] < 0 || e->w_head[c] >= EKF_WINDOW || !(e->mean[c] >= 0.0))
            return 4;
    if (e->m_n < 0 || e->m_n > EKF_NCH) return 5;
    for (int i = 0; i < e->m_n; i++)
        if (e->m_order[i] < 0 || e->m_order[i] >= EKF_NCH) return 5;
    if (e->p_count < 0 || e->p_count > EKF_P_RECENT_N || e->p_head < 0
        || e->p_head >= EKF_P_RECENT_N || !finite_all(e->p_recent, EKF_P_RECENT_N)) return 6;
    if (e->tentative && (!finite_all(e->t_x, NS) || !finite_all(e->t_P, NS * NS))) return 7;
    if (!isfinite(e->F_ref) || !isfinite(e->cross) || !isfinite(e->y_prev)
        || !isfinite(e->T_amb)) return 8;
    if (e->have_R_cal && !(isfinite(e->R_cal) && e->R_cal > 0.0)) return 10;
    for (int c = 0; c < EKF_NCH; c++)
        for (int i = 0; i < e->w_count[c]; i++) {
            int j = (e->w_head[c] + i) % EKF_WINDOW;
            if (!(e->win[c][j] >= 0.0) || !(e->raw[c][j] >= 0.0)) return 9;
        }
    return 0;
}
