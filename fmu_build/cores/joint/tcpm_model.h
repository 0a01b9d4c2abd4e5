/* tcp-muscle joint core: the state of the pulley joint of an antagonistic pair behind the FMI
 * layer (fmu_build/fmi/tcpm_core.h), Co-Simulation only. SI units throughout.
 *
 * Two muscles of lengths L_1, L_2 [m] pull on a pulley of radius r [m] through tendons of
 * stiffness k [N/m] that carry F_pre [N] at theta = 0 and the reference lengths L_ref_1,
 * L_ref_2 and only pull; the pulley has the inertia J [kg m^2] and the viscous damping
 * b [N m s/rad] (tcp_muscle.model.pulley). */
#ifndef TCPM_MODEL_H
#define TCPM_MODEL_H

#include <stddef.h>

/* error codes of a step (the FMI layer's TCPM_CS_STATUS maps them) */
enum { TCPM_OK = 0, TCPM_RANGE, TCPM_OVERLOAD, TCPM_CONTACT, TCPM_CONVERGENCE, TCPM_ERROR };

/* the parameters, in the variable table's order (JOINT_NP of them) */
enum { P_R, P_J, P_B, P_K, P_FPRE, P_LREF1, P_LREF2, JOINT_NP };

typedef struct {
    double L[2];           /* inputs: the muscles' lengths [m] */
    double p[JOINT_NP];    /* parameters (P_*) */
    double x[2];           /* state: angle [rad], rate [rad/s] */
    int n_steps;           /* integrator steps of the last communication step */
} tcpm_model;

#endif
