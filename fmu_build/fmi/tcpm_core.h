/* tcp-muscle FMI layer: variable access shared by the FMI 3.0 and FMI 2.0 layers, over the
 * model core of tcpm_model.h (the native core, the Python core or the controller core, chosen
 * at build time). tcpm_common.c implements the part that is the same for every core;
 * tcpm_core.c the rest for the muscle's cores, cores/controller/ctrl_core.c for the
 * controller's.
 * Every function returns 0 or a nonzero code with a message in msg (which names the variable,
 * its value and the allowed range); the FMI layers map codes to statuses. */
#ifndef TCPM_CORE_H
#define TCPM_CORE_H

#include <stddef.h>

#include "tcpm_model.h"

/* variable kinds and types (tcpm_vars.h is generated from the Python variable table).
 * K_P is the heating input of the drive (P_heat, V or I: TCPM_DRIVE); K_F the mechanical input
 * (F_load, or length_set in the isometric variant); K_PARAM a tunable and K_FIXED a fixed
 * parameter of the core (idx: its index in tcpm_param); K_CONST a value compiled into the FMU;
 * K_EVENT an event indicator (idx: its index); K_ELEC an electrical output of the voltage and
 * current drives (idx: E_P, E_R, E_V or E_I); K_TS the surface temperature of two thermal nodes
 * (a continuous state) and K_DER_TS its derivative. */
enum { K_TIME, K_P, K_F, K_TAMB, K_T, K_DER, K_OUT, K_LOSS, K_PARAM, K_FIXED, K_CONST, K_EVENT,
       K_ELEC, K_TS, K_DER_TS };
enum { V_F64, V_I32, V_BOOL, V_STR };

typedef struct {
    const char *name;
    int kind, type, idx;
    double f64;
    int i32;
    const char *str;
    const char *range;
} tcpm_var;

/* error codes beyond the model's TCPM_* classes */
enum { E_VR = 100, E_TYPE, E_FORBIDDEN, E_VALUE };

/* where a setter is called: which variables it may change (state: before the end of
 * initialization, when the start of T and the fixed parameters may be set) */
typedef struct { int inputs, state, tunable; } tcpm_set_rights;

typedef struct {
    tcpm_model m;
    double time;
} tcpm_core;

#define TCPM_MSG 1024

extern const tcpm_var TCPM_VARS[];
extern const int TCPM_NVARS;

void core_init(tcpm_core *c);
/* attach the core to an instance (resources: the FMU's resources folder); 0 or a code with the
 * message in msg (msg may hold a warning when 0 is returned) */
int core_open(tcpm_core *c, const char *resources, char *msg, size_t n);
void core_close(tcpm_core *c);
/* restore an FMU state into c (keeps what core_open attached) */
void core_restore(tcpm_core *c, const tcpm_core *state);
/* end of initialization: the start of T in range (core_check_start), then the whole parameter
 * set checked */
int core_exit_init(tcpm_core *c, const char *fn, char *msg, size_t n);
/* der(T) [K/s], finite, or a code */
int core_derivative(tcpm_core *c, double *der, const char *fn, char *msg, size_t n);
/* the TCPM_NX state derivatives [K/s] (core T, then T_surface for two nodes), finite, or a
 * code */
int core_derivatives(tcpm_core *c, double der[], const char *fn, char *msg, size_t n);
/* the names of the continuous states, for messages */
#define TCPM_STATE_NAMES (TCPM_NX > 1 ? "T, T_surface" : "T")
/* the TCPM_NX continuous states [K] */
void core_get_states(const tcpm_core *c, double x[]);
/* set the TCPM_NX continuous states (each checked finite first); 0 or a code */
int core_set_states(tcpm_core *c, const double x[], const char *fn, char *msg, size_t n);
/* one Co-Simulation step of h [s]: T advanced, the equilibrium solved, the time advanced; or a
 * TCPM_* code with everything rolled back to the step start */
int core_cs_step(tcpm_core *c, double h, char *msg, size_t n);
const tcpm_var *core_var(unsigned vr, int type, const char *fn, char *msg, size_t n);
int core_get_real(tcpm_core *c, unsigned vr, double *v, const char *fn, char *msg, size_t n);
int core_check_real(const tcpm_core *c, unsigned vr, double v, tcpm_set_rights rights,
                    const char *fn, char *msg, size_t n);
void core_set_real(tcpm_core *c, unsigned vr, double v);
int core_get_int(tcpm_core *c, unsigned vr, int type, int *v, const char *fn, char *msg,
                 size_t n);
int core_get_string(tcpm_core *c, unsigned vr, const char **v, const char *fn, char *msg,
                    size_t n);
/* setting an Int32/Boolean (v) or String (s) parameter: check, then set */
int core_check_other(tcpm_core *c, unsigned vr, int type, int v, const char *s,
                     tcpm_set_rights rights, const char *fn, char *msg, size_t n);
void core_set_other(tcpm_core *c, unsigned vr, int v, const char *s);
/* d(unknown)/d(known) for value references; 0 or a code */
int core_partial(tcpm_core *c, unsigned unknown, unsigned known, double *d, const char *fn,
                 char *msg, size_t n);
int core_state_finite(double v, const char *fn, char *msg, size_t n);

/* ---- the limits of the model's range: Model Exchange event indicators */
#define TCPM_NZ 3
/* z = (T - T_min [K], T_max - T [K], +1 or -1 [1]): the first two positive inside the
 * temperature range of the Table 1 CTE law; the third +1 where the coil equilibrium at the
 * present T and mechanical input exists (the strain limit, the straight rope, coil contact,
 * convergence: every limit of the mechanics), -1 where it does not */
void core_event_indicators(tcpm_core *c, double z[TCPM_NZ]);
/* nonzero (a TCPM_* code, with the message naming the limit) when a limit has been reached */
int core_limit_reached(tcpm_core *c, const char *fn, char *msg, size_t n);
/* T at the end of initialization: inside [T_min, T_max] (0, or E_VALUE with a message) */
int core_check_start(const tcpm_core *c, const char *fn, char *msg, size_t n);

/* ---- FMU states: owned by the instance that created them, looked up by address */
typedef struct {
    int me, state;
    tcpm_core c;
} tcpm_snapshot;

typedef struct {
    tcpm_snapshot **items;
    size_t n, cap;
} tcpm_state_list;

/* a new (zeroed) state appended to the list; NULL when out of memory */
tcpm_snapshot *states_new(tcpm_state_list *l);
/* the index of p in the list, or -1: p is compared, never dereferenced */
long states_find(const tcpm_state_list *l, const void *p);
void states_remove(tcpm_state_list *l, long i);
void states_clear(tcpm_state_list *l);

/* the serialized form: a header (magic, format, the build's token), the snapshot and a 64-bit
 * FNV-1a checksum over all bytes before it */
size_t core_serialized_size(void);
void core_serialize(const tcpm_snapshot *q, unsigned char *out);
/* checks size, checksum and header, that the state's me equals me and its mode is one bit of
 * modes, then every value against its range (the model core's tcpm_check_state for its own
 * fields, with self's resources); 0 or E_VALUE with a message */
int core_deserialize(tcpm_core *self, const unsigned char *in, size_t size, int me, int modes,
                     tcpm_snapshot *q, const char *fn, char *msg, size_t n);

/* the values of a deserialized state checked before it is used (each core's own: the muscle
 * cores check the layer's values, then the model core's tcpm_check_state); 0 or E_VALUE with a
 * message */
int core_check_state(tcpm_core *self, const tcpm_core *state, const char *fn, char *msg,
                     size_t n);

/* ---- the calls both FMI layers make alike; each returns 0, or a code with the message in msg */

/* nonzero when k is one of the FMU's log categories */
int core_log_category(const char *k);
/* the experiment of fmi3EnterInitializationMode / fmi2SetupExperiment: a defined tolerance
 * finite and > 0, a finite start, a defined stop time not before the start */
int core_check_experiment(int tolerance_defined, double tolerance, double start,
                          int stop_defined, double stop, const char *fn, char *msg, size_t n);
/* a Co-Simulation step from the FMU's time t: the communication point at t, h finite and > 0,
 * the end not after a defined stop time */
int core_check_step(double t, double point, double h, int stop_defined, double stop,
                    const char *fn, char *msg, size_t n);

/* the FMU-state functions: what names the state in messages ("FMUState" in FMI 3.0,
 * "FMUstate" in FMI 2.0); slot is the importer's FMUState argument (a state of the list or
 * NULL), p a state of the list. Pointers are looked up in the list, never dereferenced. */
/* the index of p in the list, or -1 with the message */
long states_own(const tcpm_state_list *l, const void *p, const char *what, const char *fn,
                char *msg, size_t n);
/* the instance (its mode, its core) into *slot: a new state when *slot is NULL */
int states_capture(tcpm_state_list *l, void **slot, int me, int state, const tcpm_core *c,
                   const char *what, const char *fn, char *msg, size_t n);
/* the state p back into the instance */
int states_restore(const tcpm_state_list *l, const void *p, tcpm_core *c, int *state,
                   const char *what, const char *fn, char *msg, size_t n);
/* *slot freed and set to NULL (NULL: nothing to do) */
int states_release(tcpm_state_list *l, void **slot, const char *what, const char *fn,
                   char *msg, size_t n);
/* p serialized into out, which has size bytes (exactly core_serialized_size(); size_fn names
 * the call that tells it) */
int states_write(const tcpm_state_list *l, const void *p, unsigned char *out, size_t size,
                 const char *what, const char *size_fn, const char *fn, char *msg, size_t n);
/* a serialized state checked (core_deserialize) and read into *slot: a new state when *slot is
 * NULL; nothing changed on an error */
int states_read(tcpm_state_list *l, void **slot, tcpm_core *self, const unsigned char *in,
                size_t size, int me, int modes, const char *what, const char *fn, char *msg,
                size_t n);

#endif
