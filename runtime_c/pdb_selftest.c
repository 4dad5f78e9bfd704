/*
 * pdb_selftest.c: the C library on its own: a short closed loop on the generated
 * RK4 model from near the equilibrium, then every failure path. Exit 0 on success.
 */
#include <math.h>
#include <stdio.h>

#include "pdb_controller.h"
#include "pdb_model.h"

static int failures = 0;

#define CHECK(cond, what)                                         \
    do {                                                          \
        if (!(cond)) {                                            \
            fprintf(stderr, "FAIL %s (line %d)\n", what, __LINE__); \
            ++failures;                                           \
        }                                                         \
    } while (0)

static void plant_step(double x[4], double u)
{
    const casadi_real *arg[PDB_RK4_SZ_ARG + 1];
    casadi_real *res[PDB_RK4_SZ_RES + 1];
    casadi_int iw[PDB_RK4_SZ_IW + 1];
    casadi_real w[PDB_RK4_SZ_W + 1];
    double h = PDB_T, xn[4];
    int i;
    arg[0] = x;
    arg[1] = &u;
    arg[2] = &h;
    res[0] = xn;
    (void)pdb_rk4(arg, res, iw, w, 0);
    for (i = 0; i < 4; ++i) {
        x[i] = xn[i];
    }
}

static int bounded(double u, double u_prev)
{
    return isfinite(u) && u >= PDB_U_MIN && u <= PDB_U_MAX
           && u - u_prev >= PDB_DU_MIN - 1e-12 && u - u_prev <= PDB_DU_MAX + 1e-12;
}

int main(void)
{
    static pdb_ws_t ws;
    pdb_info_t info;
    double x[4] = {PDB_Q1_REF + 0.1, 0.3, PDB_Q2_REF - 0.12, -0.2};
    double u = 0.0, u_prev = 0.0;
    double bad[4] = {0.0, 0.0, 0.0, 0.0};
    int k;

    CHECK(pdb_init(&ws) == PDB_OK, "init");
    for (k = 0; k < 500; ++k) {
        pdb_status_t st = pdb_step(&ws, x, &u, &info);
        CHECK(st == PDB_OK, "balancing step status");
        CHECK(info.mode == PDB_MODE_BALANCING, "mode");
        CHECK(bounded(u, u_prev), "torque bounds");
        u_prev = u;
        plant_step(x, u);
    }
    CHECK(fabs(x[0] - PDB_Q1_REF) < 1e-3 && fabs(x[2] - PDB_Q2_REF) < 1e-3, "balanced");

    /* non-finite measurement: torque ramps toward 0 */
    bad[2] = NAN;
    u_prev = u;
    CHECK(pdb_step(&ws, bad, &u, &info) == PDB_ERR_NONFINITE, "nan status");
    CHECK(bounded(u, u_prev) && info.fallback == PDB_FALLBACK_HOLD_RAMP, "nan torque");
    bad[2] = INFINITY;
    CHECK(pdb_step(&ws, bad, &u, &info) == PDB_ERR_NONFINITE, "inf status");

    /* a tiny iteration cap on a state that needs the QP */
    CHECK(pdb_set_max_iter(0) == PDB_ERR_ARG, "max_iter 0 refused");
    CHECK(pdb_set_max_iter(2) == PDB_OK, "max_iter 2");
    pdb_reset(&ws);
    x[0] = PDB_Q1_REF + 0.2; x[1] = 1.0; x[2] = PDB_Q2_REF - 0.2; x[3] = -0.5;
    u_prev = 0.0;
    {
        pdb_status_t st = pdb_step(&ws, x, &u, &info);
        CHECK(st == PDB_ERR_QP_MAXITER, "capped status");
        CHECK(info.fallback != PDB_FALLBACK_NONE && bounded(u, u_prev), "capped torque");
    }
    CHECK(pdb_set_max_iter(PDB_QP_MAX_ITER) == PDB_OK, "restore max_iter");

    /* NULL arguments */
    CHECK(pdb_step(NULL, x, &u, &info) == PDB_ERR_ARG, "null ws");
    CHECK(pdb_step(&ws, NULL, &u, &info) == PDB_ERR_ARG, "null y");
    CHECK(pdb_reset(NULL) == PDB_ERR_ARG, "null reset");

    printf("%d passed, %d failed\n", failures == 0 ? 1 : 0, failures);
    return failures == 0 ? 0 : 1;
}
