/*
 * pdb_pil_nmpc.c: processor-in-the-loop firmware of the NMPC (controller.kind = "nmpc").
 * Replays, through runtime_c/pdb_nmpc.c on the board, the calls the host's C made along a
 * closed-loop route (PDB_PIL_NMPC_EV, written by `pendubot pil` into pdb_pil_nmpc_events.h):
 *   kind 0  a sample: pdb_nmpc_feedback(x, ref) then pdb_nmpc_prepare, timed apart;
 *   kind 1  pdb_nmpc_reset(x, u_prev, ref) (a route's start, a recentring, a restart);
 *   kind 2  pdb_nmpc_set_terminal(P) (the DARE's terminal weight of a new reference);
 *   kind 3  pdb_nmpc_set_weights(Q, R) (a leg reached or left: [nmpc] hold_Q, hold_R);
 *   kind 4  pdb_nmpc_init, kinds 5 and 6 a sample and a reset with the generated reference
 *           (NULL: the folder's own x_ref, u_ref, P, Q and R, a leg to the task's equilibrium).
 * The measured states are the host loop's, so the board's torques are compared with the
 * host's one by one. Each call is counted in ticks of the board's timer 0 (under QEMU's
 * -icount, 40 instructions a tick: checked by a loop of a known count, "calib"); 32 KB of
 * stack below main's frame are painted and the high-water mark measured. It prints over
 * semihosting one line per sample (kinds 0 and 5), "s u status qp_status qp_iterations ticks_feedback
 * ticks_prepare", one per other call, "e kind status ticks", then "calib TICKS
 * INSTRUCTIONS", "stack BYTES", "ws BYTES" and "done EVENTS". Only this harness prints.
 */
#include <stdint.h>
#include <stdio.h>

#include "pdb_nmpc.h"
#include "pdb_pil_nmpc_events.h"
#include "pdb_pil_timer.h"

/* one result per event: the torque, the statuses, the ticks (prepare's apart) */
static double u_out[PDB_PIL_NMPC_N_EV];
static int st_out[PDB_PIL_NMPC_N_EV][3];
static uint32_t t_out[PDB_PIL_NMPC_N_EV][2];

static void ref_of(int i, pdb_nmpc_ref_t *r)
{
    int j;
    for (j = 0; j < PDB_NMPC_NX; ++j) {
        r->x[j] = PDB_PIL_NMPC_REFS[i][j];
    }
    r->u = PDB_PIL_NMPC_REFS[i][PDB_NMPC_NX];
}

/* e[6] when it is a whole number in [0, n), else -1 (no out-of-range conversion to int) */
static int table_index(double v, int n)
{
    return (v >= 0.0 && v < (double)n && v == (double)(int)v) ? (int)v : -1;
}

/* the events; 0, or -1 at the first event whose kind or index is outside its table */
static int run(pdb_nmpc_ws_t *ws)
{
    int k;
    for (k = 0; k < PDB_PIL_NMPC_N_EV; ++k) {
        const double *e = PDB_PIL_NMPC_EV[k];
        const int kind = table_index(e[0], 7);   /* a whole number 0..6, checked before use */
        const int of = kind <= 1 ? PDB_PIL_NMPC_N_REFS : kind == 2 ? PDB_PIL_NMPC_N_PS
                       : kind == 3 ? PDB_PIL_NMPC_N_WS : 1;
        const int idx = (kind >= 0 && kind <= 3) ? table_index(e[6], of) : 0;
        pdb_nmpc_ref_t ref;
        pdb_nmpc_info_t info = {0, -1, 0};
        double u = 0.0;
        int st = PDB_NMPC_ERR_ARG;
        if (kind < 0 || idx < 0) {
            printf("bad event %d\n", k);
            return -1;
        }
        t_out[k][1] = 0u;
        if (kind == 0 || kind == 1) {
            ref_of(idx, &ref);
        }
        ticks_start();
        if (kind == 0 || kind == 5) {
            st = pdb_nmpc_feedback(ws, e + 1, kind == 0 ? &ref : NULL, &u, &info);
            t_out[k][0] = ticks_stop();
            ticks_start();
            if (st != PDB_NMPC_ERR_ARG) {   /* as pdb_nmpc_step */
                (void)pdb_nmpc_prepare(ws);
            }
            t_out[k][1] = ticks_stop();
        } else {
            if (kind == 1 || kind == 6) {
                st = pdb_nmpc_reset(ws, e + 1, e[5], kind == 1 ? &ref : NULL);
            } else if (kind == 2) {
                st = pdb_nmpc_set_terminal(ws, PDB_PIL_NMPC_PS[idx]);
            } else if (kind == 3) {
                st = pdb_nmpc_set_weights(ws, PDB_PIL_NMPC_WS[idx], PDB_PIL_NMPC_WS[idx][16]);
            } else {
                st = pdb_nmpc_init(ws);
            }
            t_out[k][0] = ticks_stop();
        }
        u_out[k] = u;
        st_out[k][0] = st;
        st_out[k][1] = info.qp_status;
        st_out[k][2] = info.qp_iterations;
    }
    return 0;
}

int main(void)
{
    static pdb_nmpc_ws_t ws;
    uintptr_t sp, used;
    uint32_t calib;
    int k;
    timer_enable();
    if (pdb_nmpc_init(&ws) != PDB_NMPC_OK) {
        printf("init failed\n");
        return 1;
    }
    printf("pil_nmpc %d %d\n", PDB_NMPC_N, PDB_PIL_NMPC_N_EV);
    __asm volatile("mov %0, sp" : "=r"(sp));
    stack_paint(sp);
    calib = calibrate();
    if (run(&ws) != 0) {
        return 1;
    }
    used = stack_used(sp);
    for (k = 0; k < PDB_PIL_NMPC_N_EV; ++k) {
        const int kind = (int)PDB_PIL_NMPC_EV[k][0];
        if (kind == 0 || kind == 5) {
            printf("s %.17g %d %d %d %lu %lu\n", u_out[k], st_out[k][0], st_out[k][1], st_out[k][2],
                   (unsigned long)t_out[k][0], (unsigned long)t_out[k][1]);
        } else {
            printf("e %d %d %lu\n", (int)PDB_PIL_NMPC_EV[k][0], st_out[k][0],
                   (unsigned long)t_out[k][0]);
        }
    }
    printf("calib %lu %lu\n", (unsigned long)calib, (unsigned long)(2u * CALIB_LOOPS));
    printf("stack %lu\n", (unsigned long)used);
    printf("ws %lu\n", (unsigned long)sizeof ws);
    printf("done %d\n", PDB_PIL_NMPC_N_EV);
    return 0;
}
