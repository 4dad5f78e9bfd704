/*
 * pdb_route_replay.c: the host's timing harness of the route supervisor (`pendubot bench` for
 * controller.kind = "nmpc"; not part of the controller: built into libpdb_route.so, the
 * bindings' library, not into libpdb_route.a). Feeds recorded measured angles to
 * pdb_route_step_angles one sample at a time from a reset, timing each call with
 * clock_gettime(CLOCK_MONOTONIC). The supervisor is deterministic, so fed the angles its own
 * closed loop was fed it reproduces that loop (the torques and sources are written out to
 * check it).
 */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "pdb_route.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* q: n x 2 angles; writes u[n], source[n], t[n] (s). r must be initialized with a route set.
 * Returns 0, or the first non-OK status of the reset or a step (-1: a NULL argument, n < 0). */
int pdb_route_replay(pdb_route_t *r, const double *q, int n, double *u, int *source, double *t)
{
    int k, st;
    if (!r || !q || !u || !source || !t || n < 0) return -1;
    st = pdb_route_reset(r);
    if (st != PDB_ROUTE_OK) return st;
    for (k = 0; k < n; ++k) {
        pdb_route_out_t out;
        const double t0 = now_s();
        st = pdb_route_step_angles(r, q + 2 * k, &out);
        t[k] = now_s() - t0;
        if (st != PDB_ROUTE_OK) return st;
        u[k] = out.u;
        source[k] = out.source;
    }
    return 0;
}
