/* Benchmark driver of the MPC's C core (benchmarks/bench_mpc_c.py): replays recorded solve
 * inputs through tcpm_mpc_solve in one fresh state and times every solve (CLOCK_MONOTONIC).
 * Compiled into a host library with the core (mpc_core.c, the generated mpc_gen.c, DAQP).
 *
 * One sample's inputs, MPC_NZ + MPC_K + 2 * MPC_N + 5 doubles: z0[MPC_NZ], F, ref[MPC_K],
 * P_prev, T_amb, d, T_limit[MPC_N], has_P_upper (0 or 1), P_upper[MPC_N]. */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "mpc_core.h"

#define STRIDE (MPC_NZ + MPC_K + 2 * MPC_N + 5)

int tcpm_mpc_replay_stride(void) { return STRIDE; }

/* n samples of `in`, `passes` times over (a fresh state each pass) with the settings t;
   times_ns[n * passes] and power[n] (the last pass's commands). Returns 0, or -1 when the work
   cannot be set up. */
int tcpm_mpc_replay(int n, int passes, const tcpm_mpc_tuning *t, const double *in,
                    double *times_ns, double *power) {
    tcpm_mpc m;
    tcpm_mpc_work w;
    tcpm_mpc_result r;
    if (tcpm_mpc_work_init(&w) != 0) return -1;
    for (int p = 0; p < passes; p++) {
        tcpm_mpc_reset(&m);
        for (int k = 0; k < n; k++) {
            const double *s = in + (long)k * STRIDE;
            const double *z0 = s, *ref = s + MPC_NZ + 1, *tail = ref + MPC_K;
            const double *Tlim = tail + 3, *Pu = Tlim + MPC_N + 1;
            struct timespec a, b;
            clock_gettime(CLOCK_MONOTONIC, &a);
            tcpm_mpc_solve(&m, &w, t, z0, s[MPC_NZ], ref, tail[0], tail[1], tail[2], Tlim,
                           Tlim[MPC_N] != 0.0 ? Pu : NULL, &r);
            clock_gettime(CLOCK_MONOTONIC, &b);
            times_ns[(long)p * n + k] = (double)(b.tv_sec - a.tv_sec) * 1e9 +
                                        (double)(b.tv_nsec - a.tv_nsec);
            if (p == passes - 1) power[k] = r.power;
        }
    }
    tcpm_mpc_work_free(&w);
    return 0;
}
