/*
 * nmpc_c_bench.c: the timing harness of benchmarks/nmpc_c_timing.py (not part of the
 * runtime): replays a closed loop's measured states through the C RTI and times each
 * feedback and each preparation with clock_gettime(CLOCK_MONOTONIC). The C RTI is
 * deterministic, so fed the states its own closed loop produced it reproduces that loop
 * (the torques are written out to check it).
 */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "pdb_nmpc.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* xs: n x 4 states; writes u[n], t_fb[n], t_prep[n] (s), iters[n]; returns the number of
 * non-zero statuses, or -1 on a bad call. */
int pdb_nmpc_bench_replay(pdb_nmpc_ws_t *ws, const double *xs, int n, double u0,
                          const pdb_nmpc_ref_t *ref, double *u, double *t_fb, double *t_prep,
                          int *iters)
{
    int k, bad = 0;
    pdb_nmpc_info_t info;
    if (pdb_nmpc_init(ws) != PDB_NMPC_OK) return -1;
    if (pdb_nmpc_reset(ws, xs, u0, ref) != PDB_NMPC_OK) return -1;
    for (k = 0; k < n; ++k) {
        double t0, t1, t2;
        t0 = now_s();
        if (pdb_nmpc_feedback(ws, xs + 4 * k, ref, &u[k], &info) != PDB_NMPC_OK) ++bad;
        t1 = now_s();
        pdb_nmpc_prepare(ws);
        t2 = now_s();
        t_fb[k] = t1 - t0;
        t_prep[k] = t2 - t1;
        iters[k] = info.qp_iterations;
    }
    return bad;
}
