/*
 * pdb_qp_osqp.c: the QP by OSQP's generated embedded solver (ADMM, vector
 * updates only). OSQP keeps its iterates between solves (warm start).
 */
#include "pdb_qp.h"

#include <math.h>
#include <string.h>

#include "osqp.h"
#include "pdb_workspace.h"

static OSQPFloat zeros_n[PDB_N];
static OSQPFloat zeros_m[PDB_N_ROWS];

void pdb_qp_reset(void)
{
    (void)osqp_warm_start(&pdb_solver, zeros_n, zeros_m);
}

pdb_qp_status_t pdb_qp_solve(const double *l, const double *u, double *f, int *iterations)
{
    OSQPInt st;
    int i;
    *iterations = 0;
    if (osqp_update_data_vec(&pdb_solver, OSQP_NULL, l, u) != 0) {
        return PDB_QP_FAILED;
    }
    (void)osqp_solve(&pdb_solver);
    st = pdb_solver.info->status_val;
    *iterations = (int)pdb_solver.info->iter;
    /* the status first: OSQP writes NaN into x when it proves infeasibility */
    if (st == OSQP_PRIMAL_INFEASIBLE || st == OSQP_PRIMAL_INFEASIBLE_INACCURATE) {
        return PDB_QP_INFEASIBLE;
    }
    if (st == OSQP_MAX_ITER_REACHED || st == OSQP_SOLVED_INACCURATE) {
        /* OSQP says "solved inaccurate" only when it stopped at the cap */
        return PDB_QP_MAXITER;
    }
    if (st != OSQP_SOLVED) {
        return PDB_QP_FAILED;
    }
    for (i = 0; i < PDB_N; ++i) {
        if (!isfinite(pdb_solver.solution->x[i])) {
            return PDB_QP_NONFINITE;
        }
    }
    memcpy(f, pdb_solver.solution->x, PDB_N * sizeof f[0]);
    return PDB_QP_SOLVED;
}

void pdb_qp_shift(void)
{
    /* OSQP warm-starts from its last iterates as they are */
}

int pdb_qp_set_max_iter(int max_iter)
{
    if (max_iter < 1) {
        return -1;
    }
    pdb_solver.settings->max_iter = max_iter;
    return 0;
}

const char *pdb_qp_backend(void)
{
    return "osqp";
}
