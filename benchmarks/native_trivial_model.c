/* The trivial model core of the benchmark's baseline FMU: the same FMI layer, variables and
 * linear thermal ODE (gen_rhs, gen_heat, gen_cs_step, so an integrator takes the same steps) as the native
 * tcp-muscle FMU, but constant outputs: no equilibrium solve. Implements tcpm_model.h. */
#include "tcpm_model.h"

#include <string.h>

#include "tcpm_config.h"
#include "tcpm_gen.h"
#include "tcpm_sizes.h"

void tcpm_init(tcpm_model *m) {
    memset(m, 0, sizeof *m);
    m->T = TCPM_START_T;
    m->Tamb = TCPM_START_TAMB;
    m->P = TCPM_START_P;
    m->F = TCPM_START_F;
    m->th[0] = TCPM_DENSITY;
    m->th[1] = TCPM_SPECIFIC_HEAT;
    m->th[2] = TCPM_H_CONV;
    m->th[3] = TCPM_SURFACE_FACTOR;
    m->strain_limit = TCPM_STRAIN_LIMIT;
    const double el[3] = TCPM_EL_START;
    memcpy(m->el, el, sizeof m->el);
    m->Ts = TCPM_START_TS;
}

int tcpm_solve(tcpm_model *m, char *msg, size_t n) {
    (void)msg; (void)n;
    if (m->eq_valid) return TCPM_OK;   /* cached as in the native model core */
    for (int i = 0; i < N_Y; i++) m->y[i] = 1.0 + i;
    m->eq_valid = 1;
    return TCPM_OK;
}

int tcpm_sensitivities(tcpm_model *m, char *msg, size_t n) {
    int e = tcpm_solve(m, msg, n);
    for (int i = 0; i < N_Y; i++) m->dy_dT[i] = m->dy_dF[i] = 0.0;
    m->sens_valid = 1;
    return e;
}

int tcpm_needs_contraction(const tcpm_model *m) {
    (void)m;
    return 0;
}

void tcpm_thermal(const tcpm_model *m, double c, int partials, tcpm_heat *h) {
    double x[2] = {m->T, m->Ts}, v[3 + N_E], dv[(3 + N_E) * N_J];
    casadi_int iw[TCPM_SZ_IW];
    double w[TCPM_SZ_W];
    const double *arg[TCPM_SZ_ARG] = {x, &m->P, &m->Tamb, &c, m->th, m->el};
    double *res[TCPM_SZ_RES] = {v, dv};
    (partials ? gen_heat : gen_rhs)(arg, res, iw, w, 0);
    h->der[0] = v[0];
    h->der[1] = v[1];
    h->loss = v[2];
    memcpy(h->e, v + 3, sizeof h->e);
    if (partials) {
        memcpy(h->d_der, dv, sizeof h->d_der);
        memcpy(h->d_loss, dv + 2 * N_J, sizeof h->d_loss);
        memcpy(h->d_e, dv + 3 * N_J, sizeof h->d_e);
    }
}

void tcpm_cs_step(const tcpm_model *m, double c, double dc_dT, double h, double x_next[2]) {
    double x[2] = {m->T, m->Ts};
    casadi_int iw[TCPM_SZ_IW];
    double w[TCPM_SZ_W];
    const double *arg[TCPM_SZ_ARG] = {x, &m->P, &m->Tamb, &c, &dc_dT, &h, m->th, m->el};
    double *res[TCPM_SZ_RES] = {x_next};
    gen_cs_step(arg, res, iw, w, 0);
}

int tcpm_check_thermal_param(int i, double v, char *msg, size_t n) {
    (void)i; (void)v; (void)msg; (void)n;
    return 0;
}

int tcpm_check_strain_limit(double v, char *msg, size_t n) {
    (void)v; (void)msg; (void)n;
    return 0;
}

/* ---- the rest of the FMI layer's core interface, as in the native core */
double tcpm_thermal_strain(double T) {
    (void)T;
    return 0.0;
}

int tcpm_open(tcpm_model *m, const char *resources, char *msg, size_t n) {
    (void)m; (void)resources; (void)msg; (void)n;
    return 0;
}

void tcpm_close(tcpm_model *m) { (void)m; }

void tcpm_restore(tcpm_model *dst, const tcpm_model *src) { *dst = *src; }

int tcpm_check_all(tcpm_model *m, char *msg, size_t n) {
    (void)m; (void)msg; (void)n;
    return 0;
}

double tcpm_param(const tcpm_model *m, int i) {
    return i >= 0 && i < 4 ? m->th[i] : m->strain_limit;
}

const char *tcpm_param_string(const tcpm_model *m, int i) {
    (void)m; (void)i;
    return "";
}

int tcpm_check_param(tcpm_model *m, int i, double v, const char *s, int initialized, char *msg,
                     size_t n) {
    (void)m; (void)s; (void)initialized;
    return i >= 0 && i < 4 ? tcpm_check_thermal_param(i, v, msg, n)
                           : tcpm_check_strain_limit(v, msg, n);
}

void tcpm_set_param(tcpm_model *m, int i, double v, const char *s) {
    (void)s;
    if (i >= 0 && i < 4) m->th[i] = v;
    else m->strain_limit = v;
}

const char *tcpm_error(const tcpm_model *m) {
    (void)m;
    return NULL;
}

int tcpm_check_state(tcpm_model *self, const tcpm_model *state, char *msg, size_t n) {
    (void)self; (void)state; (void)msg; (void)n;
    return 0;
}
