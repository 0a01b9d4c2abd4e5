/* tcp-muscle Python core: the model core interface of the FMI layer (fmu_build/fmi/), over the
 * library's Python code run by an embedded CPython.
 *
 * All state of an instance is in tcpm_model (plain data: the FMI layer copies it for FMU states
 * and rollbacks); the per-instance Python object (resources/<core module>.Instance) holds only
 * what follows from it (the validated parameter set) and is attached by tcpm_open. Every call
 * into Python holds the GIL. SI units throughout. */
#ifndef TCPM_MODEL_H
#define TCPM_MODEL_H

#include <stddef.h>

#include "tcpm_config.h"

/* error classes of the library (ValueError out of range, OverloadError, CoilContactError,
 * ConvergenceError; TCPM_ERROR: any other exception) */
enum { TCPM_OK = 0, TCPM_RANGE, TCPM_OVERLOAD, TCPM_CONTACT, TCPM_CONVERGENCE, TCPM_ERROR };

/* outputs of the coil equilibrium, in FMU order (Y_FORCE: isometric variant only) */
enum { Y_LENGTH, Y_CONTRACTION, Y_ACTUATION, Y_STIFFNESS, Y_MT, Y_MB, Y_MC, Y_FORCE, N_Y };

/* the heating quantities of the drive (K_ELEC variables): P_heat [W], R [Ohm], V [V], I [A] */
enum { E_P, E_R, E_V, E_I, N_E };
/* the knowns of the thermal partials: core temperature T, surface temperature T_surface (two
 * nodes), the heating input u (P_heat, V or I), T_amb and the contraction c (through R) */
enum { J_T, J_TS, J_U, J_TAMB, J_C, N_J };

/* the thermal model at one point: state derivatives, heat loss and the heating quantities,
 * with (on request) their partial derivatives with respect to the knowns J_* */
typedef struct {
    double der[2];      /* dT/dt, dT_surface/dt [K/s] (der[1] = 0 for one node) */
    double loss;        /* heat loss to ambient [W] */
    double e[N_E];      /* P_heat, R, V, I (power drive: e[E_P] = P_heat, the others 0) */
    double d_der[2][N_J], d_loss[N_J], d_e[N_E][N_J];
} tcpm_heat;

#define TCPM_PSTR 64      /* longest String parameter value + 1 */
#define TCPM_NEQ_MAX 32   /* fields of the library's CoilState kept as the next warm start */
#define TCPM_ERR 512

typedef struct {
    /* state [K], inputs [W, V or A; N or m; K]: P is the heating input of the drive (P_heat, V or
     * I), F the mechanical input: F_load (isotonic) or length_set (isometric); Ts the surface
     * temperature of two thermal nodes (equal to T and unused for one node) */
    double T, P, F, Tamb, Ts;
    /* parameters in table order: Float64, Int32 and Boolean values; String values */
    double pv[TCPM_NPARAMS];
    char ps[TCPM_NPARAMS][TCPM_PSTR];
    int synced;            /* the Python instance holds this parameter set */
    /* equilibrium cache: valid for (T, F, parameters) when eq_valid */
    int eq_valid, sens_valid, n_eq;
    double eq[TCPM_NEQ_MAX];    /* the last solution (CoilState fields): the next warm start */
    double y[N_Y];
    double dy_dT[N_Y], dy_dF[N_Y];
    /* thermal cache: the tcpm_heat at (th_T, th_Ts, th_P, th_Tamb, th_c) */
    int th_valid, th_partials;
    double th_T, th_Ts, th_P, th_Tamb, th_c;
    tcpm_heat th_out;
    char err[TCPM_ERR];    /* why the last tcpm_thermal / tcpm_cs_step gave NaN */
    void *py;              /* the instance's Python object: never part of an FMU state */
} tcpm_model;

void tcpm_init(tcpm_model *m);
int tcpm_solve(tcpm_model *m, char *msg, size_t n);
int tcpm_sensitivities(tcpm_model *m, char *msg, size_t n);
/* nonzero when the heating power depends on the contraction (an electrical drive with
 * R_contraction != 0): the caller then solves the equilibrium for c */
int tcpm_needs_contraction(const tcpm_model *m);
/* the thermal model at the present state and inputs and contraction c (values; partials with
 * partials != 0); NaN values, with tcpm_error saying why, when it fails */
void tcpm_thermal(const tcpm_model *m, double c, int partials, tcpm_heat *h);
/* the state (T, T_surface) after a step of h [s] with the inputs held and the contraction
 * linear in the core temperature over the step, c + dc_dT (T - T_start); NaN when it fails */
void tcpm_cs_step(const tcpm_model *m, double c, double dc_dT, double h, double x_next[2]);
int tcpm_open(tcpm_model *m, const char *resources, char *msg, size_t n);
void tcpm_close(tcpm_model *m);
void tcpm_restore(tcpm_model *dst, const tcpm_model *src);
int tcpm_check_all(tcpm_model *m, char *msg, size_t n);
double tcpm_param(const tcpm_model *m, int i);
const char *tcpm_param_string(const tcpm_model *m, int i);
int tcpm_check_param(tcpm_model *m, int i, double v, const char *s, int initialized, char *msg,
                     size_t n);
void tcpm_set_param(tcpm_model *m, int i, double v, const char *s);
const char *tcpm_error(const tcpm_model *m);
/* a state from outside (a deserialized FMU state): every field of the core's own checked
 * (parameters against their ranges, flags, caches finite) before it is used; self lends its
 * resources for the check. 0, or a nonzero code with the message in msg */
int tcpm_check_state(tcpm_model *self, const tcpm_model *state, char *msg, size_t n);

#endif
