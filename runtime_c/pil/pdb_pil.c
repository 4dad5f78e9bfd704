/*
 * pdb_pil.c: processor-in-the-loop firmware. Replays, through the controller:
 *   1. the recorded measured states of a closed-loop run (PDB_PIL_STATES), as
 *      pdb_replay does on the host;
 *   2. seeded balancing cases (PDB_PIL_CASES: u(k-1), integrator, state), each from
 *      a cold start, where the QP has many active rows;
 *   3. the measured angles of an angle-step run (PDB_PIL_ANGLES) through
 *      pdb_step_angles, the configured estimator on the board (lines "a ...");
 * all written by `pendubot pil` into pdb_pil_states.h. 32 KB of stack below
 * main's frame are painted first and the high-water mark measured over every step
 * of parts 1 and 3 (the sweep reruns part 2 after the measurement).
 * Each step is also counted in ticks of the board's timer 0; under QEMU's -icount
 * the ticks follow the instructions executed, and a loop of a known instruction
 * count calibrates them (line "calib TICKS INSTRUCTIONS"). Then it prints over
 * semihosting, one line per step: "u mode status iterations ticks", a line "cases" between the two parts,
 * then for each iteration cap of PDB_PIL_CAPS below the most iterations a case took
 * (the cases again, capped with pdb_set_max_iter: those reaching it take the fallback)
 * a line "cap CAP MAX_TICKS N_CAPPED",
 * "stack BYTES" and "done N M". The controller code is the same as on the host;
 * only this harness prints.
 */
#include <stdint.h>
#include <stdio.h>

#include "pdb_controller.h"
#include "pdb_pil_states.h"
#include "pdb_pil_timer.h"

#define N_ALL (PDB_PIL_STEPS + PDB_PIL_N_CASES)

static double u_out[N_ALL];
static int info_out[N_ALL][3];
static uint32_t ticks_out[N_ALL];

/* case i from a cold start in balancing; the ticks of its pdb_step */
static uint32_t run_case(pdb_ws_t *ws, int i, double *u, pdb_info_t *info)
{
    const double *c = PDB_PIL_CASES[i];
    (void)pdb_reset(ws);
    (void)pdb_set_history(ws, PDB_MODE_BALANCING, c[0], c[1]);
    ticks_start();
    (void)pdb_step(ws, c + 2, u, info);
    return ticks_stop();
}

static void run(pdb_ws_t *ws)
{
    pdb_info_t info;
    int k;
    for (k = 0; k < N_ALL; ++k) {
        double u = 0.0;
        if (k < PDB_PIL_STEPS) {
            ticks_start();
            (void)pdb_step(ws, PDB_PIL_STATES[k], &u, &info);
            ticks_out[k] = ticks_stop();
        } else {
            ticks_out[k] = run_case(ws, k - PDB_PIL_STEPS, &u, &info);
        }
        u_out[k] = u;
        info_out[k][0] = info.mode;
        info_out[k][1] = info.status;
        info_out[k][2] = info.iterations;
    }
}

/* the cases again under each cap below the most iterations they took: the worst
 * step and how many reached the cap; then the generated cap again */
static void sweep_caps(pdb_ws_t *ws)
{
    int most = 0, c, i;
    for (i = 0; i < PDB_PIL_N_CASES; ++i) {
        if (info_out[PDB_PIL_STEPS + i][2] > most) {
            most = info_out[PDB_PIL_STEPS + i][2];
        }
    }
    for (c = 0; c < PDB_PIL_N_CAPS; ++c) {
        uint32_t worst = 0u;
        int capped = 0;
        if (PDB_PIL_CAPS[c] >= most || pdb_set_max_iter(PDB_PIL_CAPS[c]) != PDB_OK) {
            continue;
        }
        for (i = 0; i < PDB_PIL_N_CASES; ++i) {
            pdb_info_t info;
            double u = 0.0;
            const uint32_t t = run_case(ws, i, &u, &info);
            worst = t > worst ? t : worst;
            capped += info.status == PDB_ERR_QP_MAXITER;
        }
        printf("cap %d %lu %d\n", PDB_PIL_CAPS[c], (unsigned long)worst, capped);
    }
    (void)pdb_set_max_iter(PDB_QP_MAX_ITER);
}

/* the angle-step run (PDB_PIL_ANGLES) through pdb_step_angles, from a reset: the
 * estimator on the board; printed as "a u mode status iterations ticks" */
static double au_out[PDB_PIL_N_ANGLES > 0 ? PDB_PIL_N_ANGLES : 1];
static int ainfo_out[PDB_PIL_N_ANGLES > 0 ? PDB_PIL_N_ANGLES : 1][3];
static uint32_t aticks_out[PDB_PIL_N_ANGLES > 0 ? PDB_PIL_N_ANGLES : 1];

static void run_angles(pdb_ws_t *ws)
{
    pdb_info_t info;
    int k;
    (void)pdb_reset(ws);
    for (k = 0; k < PDB_PIL_N_ANGLES; ++k) {
        double u = 0.0;
        ticks_start();
        (void)pdb_step_angles(ws, PDB_PIL_ANGLES[k], &u, &info);
        aticks_out[k] = ticks_stop();
        au_out[k] = u;
        ainfo_out[k][0] = info.mode;
        ainfo_out[k][1] = info.status;
        ainfo_out[k][2] = info.iterations;
    }
}

static void print_angles(void)
{
    int k;
    for (k = 0; k < PDB_PIL_N_ANGLES; ++k) {
        printf("a %.17g %d %d %d %lu\n", au_out[k], ainfo_out[k][0], ainfo_out[k][1],
               ainfo_out[k][2], (unsigned long)aticks_out[k]);
    }
}

int main(void)
{
    static pdb_ws_t ws;
    uintptr_t sp;
    uintptr_t used;
    uint32_t calib;
    int k;
    timer_enable();
    if (pdb_init(&ws) != PDB_OK) {
        printf("init failed\n");
        return 1;
    }
    printf("pil %s %s %d %d\n", pdb_design_hash(), pdb_qp_backend(), PDB_PIL_STEPS, PDB_PIL_N_CASES);
    __asm volatile("mov %0, sp" : "=r"(sp));
    stack_paint(sp);
    calib = calibrate();
    run(&ws);
    run_angles(&ws);   /* inside the painted stack's measurement too */
    used = stack_used(sp);
    for (k = 0; k < N_ALL; ++k) {
        if (k == PDB_PIL_STEPS) {
            printf("cases\n");
        }
        printf("%.17g %d %d %d %lu\n", u_out[k], info_out[k][0], info_out[k][1], info_out[k][2],
               (unsigned long)ticks_out[k]);
    }
    printf("calib %lu %lu\n", (unsigned long)calib, (unsigned long)(2u * CALIB_LOOPS));
    sweep_caps(&ws);
    print_angles();
    printf("stack %lu\n", (unsigned long)used);
    printf("done %d %d\n", PDB_PIL_STEPS, PDB_PIL_N_CASES);
    return 0;
}
