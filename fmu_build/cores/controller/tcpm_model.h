/* tcp-muscle controller core: the state of a sampled PID controller behind the FMI layer
 * (fmu_build/fmi/tcpm_core.h), Co-Simulation only. SI units throughout.
 *
 * The law is that of tcp_muscle.controllers.pid.PIDController with a length measurement: the
 * contraction from the measured length, a discrete PI(D) with output limits and
 * back-calculation anti-windup, the controller's thermal model driven by the applied power, the
 * load estimated from the measured length (Newton in F of the library's contraction c(T, F),
 * then a first-order filter) and the strain guard (the temperature at which that load reaches
 * the strain limit caps the reference and, through a P-override, the power). With a voltage
 * drive the planned power is converted with the model's resistance and limited to V_max. */
#ifndef TCPM_MODEL_H
#define TCPM_MODEL_H

#include <stddef.h>

/* error codes of a step (the FMI layer's TCPM_CS_STATUS maps them) */
enum { TCPM_OK = 0, TCPM_RANGE, TCPM_OVERLOAD, TCPM_CONTACT, TCPM_CONVERGENCE, TCPM_ERROR };

/* the tunable parameters, in the variable table's order (CTRL_NP of them) */
enum { P_KP, P_TI, P_TD, P_TT, P_ND, P_B, P_PMAX, P_TMARGIN, P_GGAIN, P_FMARGIN, P_VMAX,
       CTRL_NP };

/* the status output: what the last step did */
enum { ST_OK = 0, ST_SKIPPED = 1, ST_FAILED = 2 };

typedef struct {
    /* inputs: measured length [m], reference contraction [1], ambient temperature told [K] */
    double length, ref, Tamb;
    /* tunable parameters (P_*) */
    double p[CTRL_NP];
    /* controller state */
    double I, D, y_prev;       /* integrator [W], derivative term [W], last contraction [1] */
    int have_prev;             /* y_prev holds a measurement */
    double T_model;            /* the thermal model's temperature [K] */
    double F, F_raw;           /* load estimate, filtered and raw [N] */
    double u, P;               /* last command (P_heat [W] or V [V]), the power it heats [W] */
    /* what the last step computed (outputs) */
    double y, r, r_max, T_guard, guard_hold;
    int guarded;               /* the strain guard was active in the last step */
    int status;                /* ST_* of the last step */
    int n_skipped;             /* measurements skipped so far */
} tcpm_model;

#endif
