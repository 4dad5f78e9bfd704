/*
 * pdb_pil.c: processor-in-the-loop firmware. Replays, through the controller:
 *   1. the recorded measured states of a closed-loop run (PDB_PIL_STATES), as
 *      pdb_replay does on the host;
 *   2. seeded balancing cases (PDB_PIL_CASES: u(k-1), integrator, state), each from
 *      a cold start, where the QP has many active rows;
 * all written by `pendubot pil` into pdb_pil_states.h. 32 KB of stack below
 * main's frame are painted first and the high-water mark measured over every step. Then it
 * prints over semihosting, one line per step: "u mode status iterations", a line
 * "cases" between the two parts, "stack BYTES" and "done N M". The controller code
 * is the same as on the host; only this harness prints.
 */
#include <stdint.h>
#include <stdio.h>

#include "pdb_controller.h"
#include "pdb_pil_states.h"

#define PAINT 0xC5C5C5C5u
#define PAINT_WORDS 8192u   /* 32 KB below main's frame (newlib's start-up puts the stack
                             * where semihosting's HEAPINFO says: paint relative to it) */
#define N_ALL (PDB_PIL_STEPS + PDB_PIL_N_CASES)

static double u_out[N_ALL];
static int info_out[N_ALL][3];

static void run(pdb_ws_t *ws)
{
    pdb_info_t info;
    int k;
    for (k = 0; k < N_ALL; ++k) {
        const double *y;
        double u = 0.0;
        if (k < PDB_PIL_STEPS) {
            y = PDB_PIL_STATES[k];
        } else {
            const double *c = PDB_PIL_CASES[k - PDB_PIL_STEPS];
            (void)pdb_reset(ws);
            (void)pdb_set_history(ws, PDB_MODE_BALANCING, c[0], c[1]);
            y = c + 2;
        }
        (void)pdb_step(ws, y, &u, &info);
        u_out[k] = u;
        info_out[k][0] = info.mode;
        info_out[k][1] = info.status;
        info_out[k][2] = info.iterations;
    }
}

int main(void)
{
    static pdb_ws_t ws;
    uintptr_t sp;
    volatile uint32_t *here, *bottom, *p;
    uintptr_t used;
    int k;
    if (pdb_init(&ws) != PDB_OK) {
        printf("init failed\n");
        return 1;
    }
    printf("pil %s %s %d %d\n", pdb_design_hash(), pdb_qp_backend(), PDB_PIL_STEPS, PDB_PIL_N_CASES);
    __asm volatile("mov %0, sp" : "=r"(sp));
    here = (volatile uint32_t *)(sp & ~(uintptr_t)7u) - 4;   /* just below main's own stack */
    bottom = here - PAINT_WORDS;
    for (p = bottom; p < here; ++p) {
        *p = PAINT;
    }
    run(&ws);
    for (p = bottom; p < here && *p == PAINT; ++p) {
    }
    used = sp - (uintptr_t)p;   /* PAINT_WORDS * 4 or more means: at least that */
    for (k = 0; k < N_ALL; ++k) {
        if (k == PDB_PIL_STEPS) {
            printf("cases\n");
        }
        printf("%.17g %d %d %d\n", u_out[k], info_out[k][0], info_out[k][1], info_out[k][2]);
    }
    printf("stack %lu\n", (unsigned long)used);
    printf("done %d %d\n", PDB_PIL_STEPS, PDB_PIL_N_CASES);
    return 0;
}
