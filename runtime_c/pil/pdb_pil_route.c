/*
 * pdb_pil_route.c: processor-in-the-loop firmware of the route supervisor (runtime_c/pdb_route.c,
 * controller.kind = "nmpc"). Replays, on the board, the measured angles the host's C supervisor
 * was fed along a closed-loop route on a simulated rig (PDB_PIL_ROUTE_Q, NaN where a sample
 * was missing; written by `pendubot pil --supervisor` into pdb_pil_route_angles.h): the same
 * route (PDB_PIL_ROUTE_SPEC), pdb_route_step_angles once a sample, each counted in ticks of
 * the board's timer 0 (under QEMU's -icount, 40 instructions a tick: "calib"). The board's
 * torques are compared with the host's by the caller. 32 KB of stack below main's frame are
 * painted and the high-water mark measured. It prints over semihosting one line per sample,
 * "s u leg source status ticks", then "calib TICKS INSTRUCTIONS", "stack BYTES", "ws BYTES"
 * and "done SAMPLES". Only this harness prints.
 */
#include <stdint.h>
#include <stdio.h>

#include "pdb_route.h"
#include "pdb_pil_route_angles.h"
#include "pdb_pil_timer.h"

static pdb_route_out_t out[PDB_PIL_ROUTE_N];
static uint32_t ticks[PDB_PIL_ROUTE_N];

int main(void)
{
    static pdb_route_t r;
    const pdb_route_spec_t spec = PDB_PIL_ROUTE_SPEC;
    uintptr_t sp, used;
    uint32_t calib;
    int k;
    timer_enable();
    if (pdb_route_init(&r) != PDB_ROUTE_OK || pdb_route_set(&r, &spec) != PDB_ROUTE_OK ||
        pdb_route_reset(&r) != PDB_ROUTE_OK) {
        printf("init failed\n");
        return 1;
    }
    printf("pil_route %d\n", PDB_PIL_ROUTE_N);
    __asm volatile("mov %0, sp" : "=r"(sp));
    stack_paint(sp);
    calib = calibrate();
    for (k = 0; k < PDB_PIL_ROUTE_N; ++k) {
        ticks_start();
        (void)pdb_route_step_angles(&r, PDB_PIL_ROUTE_Q[k], &out[k]);
        ticks[k] = ticks_stop();
    }
    used = stack_used(sp);
    for (k = 0; k < PDB_PIL_ROUTE_N; ++k) {
        printf("s %.17g %d %d %d %lu\n", out[k].u, out[k].leg, out[k].source, out[k].status,
               (unsigned long)ticks[k]);
    }
    printf("calib %lu %lu\n", (unsigned long)calib, (unsigned long)(2u * CALIB_LOOPS));
    printf("stack %lu\n", (unsigned long)used);
    printf("ws %lu\n", (unsigned long)sizeof r);
    printf("done %d\n", PDB_PIL_ROUTE_N);
    return 0;
}
