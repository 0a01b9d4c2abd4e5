/* tcp-muscle controller core: the variable access of the FMI layer (fmi/tcpm_core.h) for the
 * sampled PID of tcpm_model.h; the layer's tcpm_common.c does the value-reference lookup, the
 * FMU states and the checks of the experiment and of a step, ctrl_interface.h and
 * cs_only_core.h what this core shares with the MPC core and with every Co-Simulation-only
 * core.
 *
 * One Co-Simulation step is one sample: fmi3DoStep / fmi2DoStep from t with the step h equal to
 * the sample time CTRL_DT computes the command from the inputs set for t (the measured length
 * and the reference at t), advances the controller's state and holds the command as the output
 * for the interval [t, t + h]. Another step size is refused (fmi3Error / fmi2Error, a message
 * naming it): the discrete law, the load filter and the model step are those of CTRL_DT.
 * A measurement that is not finite or outside (0, CTRL_LENGTH_MAX] m is skipped: the command,
 * the integrator and the load estimate are held, the thermal model advances with the held
 * power, and the status output says so. A step whose values overflow (gains or limits far
 * outside any muscle's) keeps the state of its start and commands zero power (status 2). No
 * allocation after instantiation. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ctrl_gen.h"
#include "ctrl_shared.h"
#include "ctrl_sizes.h"
#include "tcpm_config.h"
#include "tcpm_core.h"

#define CS_ONLY_ATTACHES_NOTHING 1
#define CS_ONLY_NP CTRL_NP
#define CTRL_MEASURES_T_R 0
#include "ctrl_interface.h"   /* with cs_only_core.h: the kinds C_*, the parameter table,
                                 * call, check_real */

/* the Float64 outputs (C_OUT idx) and the Int32/Boolean ones (C_IOUT idx) */
enum { O_U, O_P, O_Y, O_R, O_RMAX, O_TGUARD, O_TEST, O_FEST };
enum { I_STATUS, I_NSKIPPED, I_GUARD };

static double model_step(double T, double P, double Tamb) {
    double in[4] = {T, P, Tamb, CTRL_DT}, out;
    call(ctrl_thermal_step, in, 4, &out, 1);
    return out;
}

#if CTRL_STRAIN
/* LoadFromLength.update: Newton in F of c(T, F) = y from the last raw estimate (four
 * iterations, stopped where the slope is not negative), clipped to [0, CTRL_F_MAX], then the
 * first-order filter */
static void load_update(tcpm_model *m, double y, double T) {
    double F = m->F_raw;
    for (int k = 0; k < 4; k++) {
        double in[2] = {T, F}, out[2];
        call(ctrl_load_slope, in, 2, out, 2);
        if (!(isfinite(out[0]) && out[1] < 0.0)) break;
        F = F - (out[0] - y) / out[1];
        F = F < 0.0 ? 0.0 : (F > CTRL_F_MAX ? CTRL_F_MAX : F);   /* np.clip */
    }
    if (isfinite(F)) m->F_raw = F;
    m->F = CTRL_LOAD_POLE * m->F + (1.0 - CTRL_LOAD_POLE) * m->F_raw;
}

/* StrainLimit.temperature: the tabulated strain-limit temperature [K] of load F [N]
 * (-inf: none allowed), interpolated less the interval's curvature error */
static double strain_temperature(double F) {
    return strain_table_temperature(STRAIN_LOADS, STRAIN_TEMPS, STRAIN_DROP, CTRL_STRAIN_N, F);
}
#endif

/* PID.update with the output limits [0, u_max] and the temperature guard (guard: T finite) */
static double pid_update(tcpm_model *m, double r, double y, double T, double u_max) {
    const double *p = m->p;
    double e = r - y;
    double P = p[P_KP] * (p[P_B] * r - y);
    if (p[P_TD] > 0) {
        double yp = m->have_prev ? m->y_prev : y;
        double a = p[P_TD] / (p[P_TD] + p[P_ND] * CTRL_DT);
        m->D = a * m->D - p[P_KP] * p[P_TD] / (p[P_TD] + p[P_ND] * CTRL_DT) * (y - yp);
    }
    m->y_prev = y;
    m->have_prev = 1;
    double v = P + m->I + m->D;
    double u = pymin(pymax(v, 0.0), u_max);
    if (m->guarded && isfinite(T))
        u = pymax(0.0, pymin(u, m->guard_hold + p[P_GGAIN] * (m->T_guard - T)));
    m->I += p[P_KP] * CTRL_DT / p[P_TI] * e + CTRL_DT / p[P_TT] * (u - v);
    return u;
}

/* one sample (PIDController.control with a length measurement) */
static void sample(tcpm_model *m) {
    const double *p = m->p;
    if (!(isfinite(m->length) && m->length > 0.0 && m->length <= CTRL_LENGTH_MAX)) {
        m->status = ST_SKIPPED;   /* command, integrator and load estimate held */
        if (m->n_skipped < 2147483647) m->n_skipped++;
        m->T_model = model_step(m->T_model, m->P, m->Tamb);
        return;
    }
    m->status = ST_OK;
    double y = (CTRL_L0 - m->length) / CTRL_L0;
    double T_use = m->T_model, T_best = T_use;
    m->y = y;
#if CTRL_STRAIN
    load_update(m, y, T_use);
    double T_s = strain_temperature(m->F + p[P_FMARGIN]);
    if (T_s < CTRL_T_MAX) {
        double T_lim = pymin(CTRL_T_MAX - p[P_TMARGIN], pymax(T_s - p[P_TMARGIN], CTRL_T_AMB));
        double in[2] = {T_lim, m->F};
        call(ctrl_contraction, in, 2, &m->r_max, 1);
        m->T_guard = T_lim;
        in[1] = CTRL_T_AMB;
        call(ctrl_hold_power, in, 2, &m->guard_hold, 1);
        m->guarded = 1;
    } else {
        m->r_max = INFINITY;
        m->guarded = 0;
    }
#else
    m->r_max = INFINITY;
    m->guarded = 0;
#endif
    double r = pymin(m->ref, m->r_max);
    m->r = r;
    double u_max = p[P_PMAX];
#if CTRL_DRIVE
    u_max = pymin(u_max, p[P_VMAX] * p[P_VMAX] / resistance(T_use, y));
#endif
    double u = pid_update(m, r, y, m->guarded ? T_use : NAN, u_max);
    double v = u;
#if CTRL_DRIVE
    double R = resistance(T_best, y);
    v = drive_voltage(u, R, p[P_VMAX], &u);
#else
    (void)T_best;
#endif
    m->u = v;
    m->P = u;
    m->T_model = model_step(m->T_model, u, m->Tamb);
}

/* ------------------------------------------------------------------ the core interface */

void core_init(tcpm_core *c) {
    tcpm_model *m = &c->m;
    memset(c, 0, sizeof *c);
    m->length = CTRL_START_LENGTH;
    m->ref = 0.0;
    m->Tamb = CTRL_T_AMB;
    memcpy(m->p, P_START, sizeof m->p);
    m->I = CTRL_U0;
    m->T_model = CTRL_T_AMB;
    m->F = m->F_raw = CTRL_F0;
    m->T_guard = CTRL_T_MAX;
    m->r_max = INFINITY;
}

/* every value a step leaves that an output or the next step reads is finite (the
 * contractions: not NaN) */
static int step_finite(const tcpm_model *m) {
    return isfinite(m->u) && isfinite(m->P) && isfinite(m->I) && isfinite(m->D)
           && isfinite(m->T_model) && isfinite(m->F) && isfinite(m->F_raw)
           && isfinite(m->guard_hold) && !isnan(m->r) && !isnan(m->y);
}

/* a value overflowed (gains or limits far outside any muscle's): the state of the step's
 * start, zero power, the status raised; never a NaN out */
static void failed_step(tcpm_model *m, const tcpm_model *before) {
    int skipped = m->n_skipped;
    *m = *before;
    m->n_skipped = skipped;
    m->u = m->P = 0.0;
    m->status = ST_FAILED;
    double T = model_step(m->T_model, 0.0, m->Tamb);
    if (isfinite(T)) m->T_model = T;
}

/* ---- variable access: the outputs (ctrl_interface.h reads and sets the rest) */

static double out_value(const tcpm_model *m, int idx) {
    switch (idx) {
    case O_U: return m->u;
    case O_P: return m->P;
    case O_Y: return m->y;
    case O_R: return m->r;
    case O_RMAX: return m->guarded ? m->r_max : 1.0;   /* no cap: 1 (a full contraction) */
    case O_TGUARD: return m->guarded ? m->T_guard : CTRL_T_MAX;
    case O_TEST: return m->T_model;
    case O_FEST: return m->F;
    default: return 0.0;
    }
}

static int int_value(const tcpm_model *m, const tcpm_var *x) {
    if (x->kind != C_IOUT) return x->i32;
    return x->idx == I_STATUS ? m->status : x->idx == I_NSKIPPED ? m->n_skipped : m->guarded;
}

/* a deserialized state's controller values (ctrl_interface.h checked the rest) */
static int check_state_values(const tcpm_model *m, const char *fn, char *msg, size_t n) {
    const double fin[] = {m->I, m->D, m->T_model, m->F, m->F_raw, m->u, m->P, m->guard_hold,
                          m->T_guard};
    for (size_t i = 0; i < sizeof fin / sizeof fin[0]; i++)
        if (!isfinite(fin[i])) BAD("%s: the state's controller value %zu = %g is not finite",
                                   fn, i, fin[i]);
    if (!(m->u >= 0.0 && m->P >= 0.0 && m->F >= 0.0 && m->F_raw >= 0.0 && m->T_model > 0.0))
        BAD("%s: the state's command, load estimate or model temperature is out of range", fn);
    if ((m->have_prev != 0 && m->have_prev != 1) || (m->guarded != 0 && m->guarded != 1)
        || (m->status != ST_OK && m->status != ST_SKIPPED && m->status != ST_FAILED)
        || m->n_skipped < 0)
        BAD("%s: the state's flags are not those of a controller state", fn);
    if (isnan(m->y) || isnan(m->r) || isnan(m->r_max) || isnan(m->y_prev))
        BAD("%s: the state holds a NaN contraction", fn);
    return 0;
}
