/*
 * pdb_driver_sim.c: the nonlinear plant in-process, stepped by the generated RK4
 * model (pdb_rk4: its substeps are baked in at generation) over one period per
 * write, with optional torque disturbance, sensor noise and encoder quantization.
 * With truth = 1 the plant is the campaign's truth plant instead (pdb_truth_rk4 of
 * pdb_plant.c: eqs. (4)-(5) with viscous and Coulomb friction, its parameters p),
 * so the target can run on a known rig that is not the design's.
 */
#include "pdb_driver_sim.h"

#include <math.h>
#include <stddef.h>

#include "pdb_data.h"
#include "pdb_model.h"
#include "pdb_plant.h"

#define TWO_PI 6.28318530717958647692

static double uniform01(pdb_sim_t *s)
{
    /* xorshift64*: deterministic for a seed, good enough for sensor noise */
    uint64_t x = s->rng;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    s->rng = x;
    return ((double)((x * 2685821657736338717ULL) >> 11) + 0.5) / 9007199254740992.0;
}

static double gauss(pdb_sim_t *s)
{
    double a = uniform01(s), b = uniform01(s);
    return sqrt(-2.0 * log(a)) * cos(TWO_PI * b);
}

static double quantize(double angle, long counts)
{
    double q;
    if (counts <= 0) {
        return angle;
    }
    q = TWO_PI / (double)counts;
    return q * floor(angle / q + 0.5);
}

static int sim_open(void *state)
{
    pdb_sim_t *s = state;
    if (s->rng == 0) {
        s->rng = 0x9E3779B97F4A7C15ULL;   /* xorshift must not start at 0 */
    }
    return 0;
}

static uint32_t sim_read(void *state, uint32_t k, double y[4])
{
    pdb_sim_t *s = state;
    int i;
    (void)k;
    for (i = 0; i < 4; ++i) {
        double sd = (i % 2 == 0) ? s->noise_angle : s->noise_rate;
        y[i] = s->x[i] + (sd > 0.0 ? sd * gauss(s) : 0.0);
    }
    y[0] = quantize(y[0], s->counts_per_rev);
    y[2] = quantize(y[2], s->counts_per_rev);
    if (s->angles_only) {
        y[1] = y[3] = NAN;
        return PDB_IO_ANGLES;
    }
    return 0u;
}

/* one period of the truth plant with parameters s->p, u held */
static void truth_step(pdb_sim_t *s, double u, double xn[4])
{
    const casadi_real *arg[PDB_TRUTH_RK4_SZ_ARG + 1];
    casadi_real *res[PDB_TRUTH_RK4_SZ_RES + 1];
    casadi_int iw[PDB_TRUTH_RK4_SZ_IW + 1];
    casadi_real w[PDB_TRUTH_RK4_SZ_W + 1];
    double h = PDB_T;
    arg[0] = s->x;
    arg[1] = &u;
    arg[2] = s->p;
    arg[3] = &h;
    res[0] = xn;
    (void)pdb_truth_rk4(arg, res, iw, w, 0);
}

static void sim_write(void *state, uint32_t k, double u, int status)
{
    pdb_sim_t *s = state;
    const casadi_real *arg[PDB_RK4_SZ_ARG + 1];
    casadi_real *res[PDB_RK4_SZ_RES + 1];
    casadi_int iw[PDB_RK4_SZ_IW + 1];
    casadi_real w[PDB_RK4_SZ_W + 1];
    double h = PDB_T, ut = u + s->disturbance, xn[4];
    int i;
    (void)k;
    (void)status;
    arg[0] = s->x;
    arg[1] = &ut;
    arg[2] = &h;
    res[0] = xn;
    if (s->truth) {
        truth_step(s, ut, xn);
    } else {
        (void)pdb_rk4(arg, res, iw, w, 0);
    }
    for (i = 0; i < 4; ++i) {
        s->x[i] = xn[i];
    }
}

static void sim_close(void *state)
{
    (void)state;
}

pdb_driver_t pdb_driver_sim(pdb_sim_t *sim)
{
    pdb_driver_t d = {"sim", NULL, sim_open, sim_read, sim_write, sim_close};
    d.state = sim;
    return d;
}
