/*
 * pdb_nmpc_replay.c: the host's timing harness of the NMPC (`pendubot bench` for
 * controller.kind = "nmpc"; not part of the controller). Replays a recorded sequence of
 * calls (the events of target/pil_nmpc.py's Recorder: the same the PIL firmware replays)
 * through pdb_nmpc_*, timing each with clock_gettime(CLOCK_MONOTONIC): a sample's feedback
 * and its preparation apart. The NMPC is deterministic, so fed the states its own closed
 * loop produced it reproduces that loop (the torques are written out to check it).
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

/* The index of an event's table entry: e[6] when it is a whole number in [0, n), else -1
 * (also for a NaN: no conversion of an out-of-range double to int). */
static int table_index(double v, int n)
{
    return (v >= 0.0 && v < (double)n && v == (double)(int)v) ? (int)v : -1;
}

/* ev: n x 7 (kind, x[4], u_prev or R, index; kinds 0 step, 1 reset, 2 set_terminal,
 * 3 set_weights, 4 init, 5 step and 6 reset with the generated reference: no index), refs:
 * x[4], u per row (n_refs rows); Ps: 16 per row (n_Ps); Ws: Q[16], R per row (n_Ws). Writes
 * per event u[n], status[n], iterations[n], t[n][2] (s: the call, and a step's preparation,
 * skipped as pdb_nmpc_step skips it after PDB_NMPC_ERR_ARG). Returns 0, or -1 on a bad call
 * (NULL, n < 0, an unknown kind, an index outside its table). */
int pdb_nmpc_replay(pdb_nmpc_ws_t *ws, const double *ev, int n, const double *refs, int n_refs,
                    const double *Ps, int n_Ps, const double *Ws, int n_Ws, double *u,
                    int *status, int *iterations, double *t)
{
    int k;
    if (!ws || !ev || !refs || !Ps || !Ws || !u || !status || !iterations || !t || n < 0) {
        return -1;
    }
    if (pdb_nmpc_init(ws) != PDB_NMPC_OK) return -1;
    for (k = 0; k < n; ++k) {
        const double *e = ev + 7 * k;
        const int kind = table_index(e[0], 7);   /* a whole number 0..6, checked before use */
        const int of = kind <= 1 ? n_refs : kind == 2 ? n_Ps : kind == 3 ? n_Ws : 1;
        const int i = (kind >= 0 && kind <= 3) ? table_index(e[6], of) : 0;
        pdb_nmpc_ref_t ref;
        pdb_nmpc_info_t info = {0, -1, 0};
        double t0, t1, t2, uk = 0.0;
        int j, st;
        if (kind < 0 || i < 0) {
            return -1;
        }
        if (kind == 0 || kind == 1) {   /* index: a reference (else a P or a weight pair) */
            for (j = 0; j < PDB_NMPC_NX; ++j) ref.x[j] = refs[5 * i + j];
            ref.u = refs[5 * i + PDB_NMPC_NX];
        }
        t0 = now_s();
        if (kind == 0 || kind == 5) {
            st = pdb_nmpc_feedback(ws, e + 1, kind == 0 ? &ref : NULL, &uk, &info);
            t1 = now_s();
            if (st != PDB_NMPC_ERR_ARG) (void)pdb_nmpc_prepare(ws);
            t2 = now_s();
        } else {
            if (kind == 1 || kind == 6) {
                st = pdb_nmpc_reset(ws, e + 1, e[5], kind == 1 ? &ref : NULL);
            } else if (kind == 2) {
                st = pdb_nmpc_set_terminal(ws, Ps + 16 * i);
            } else if (kind == 3) {
                st = pdb_nmpc_set_weights(ws, Ws + 17 * i, Ws[17 * i + 16]);
            } else {
                st = pdb_nmpc_init(ws);
            }
            t1 = t2 = now_s();
        }
        u[k] = uk;
        status[k] = st;
        iterations[k] = info.qp_iterations;
        t[2 * k] = t1 - t0;
        t[2 * k + 1] = t2 - t1;
    }
    return 0;
}
