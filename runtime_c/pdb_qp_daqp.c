/*
 * pdb_qp_daqp.c: the QP by DAQP's dual active-set method (vendor/daqp), on a
 * workspace laid out here in static arrays: no setup call, no allocation.
 *
 * The QP min s f'f s.t. l <= A f <= u is DAQP's least-distance problem in
 * u = R f (R = sqrt(2 s) I): min 1/2 |u|^2 s.t. d_lo <= M u <= d_hi, where the
 * rows of M = A R^-1 are normalized at generation time (PDB_DAQP_M, with the
 * row scaling PDB_DAQP_SCALING and diag R^-1 = PDB_DAQP_RINVD). Each solve only
 * scales the new bounds; the working set and its LDL' factors are kept from the
 * previous solve (warm start) until pdb_qp_reset.
 */
#include "pdb_qp.h"

#include <math.h>
#include <string.h>

#include "auxiliary.h"
#include "daqp.h"

#define NV PDB_N
#define NC PDB_N_ROWS
/* a working set holds at most NV + 1 constraints (DAQP's own sizing) */
#define NW (NV + 1)

static c_float dupper[NC], dlower[NC], mu[NC];
static int sense[NC];
static c_float lam[NW], lam_star[NW], d_ldl[NW], xldl[NW], zldl[NW];
static c_float l_ldl[NW * (NW + 1) / 2];
static int ws_ids[NW];
static c_float u_ldp[NV], xold[NV];
static int prox_mask[NV];
static DAQPSettings settings;
static DAQPProblem problem;
static DAQPWorkspace work;
static int ready = 0;

static void setup(void)
{
    memset(&settings, 0, sizeof settings);
    settings.primal_tol = PDB_DAQP_PRIMAL_TOL;
    settings.dual_tol = DAQP_DEFAULT_DUAL_TOL;
    settings.zero_tol = DAQP_DEFAULT_ZERO_TOL;
    settings.pivot_tol = DAQP_DEFAULT_PIVOT_TOL;
    settings.progress_tol = DAQP_DEFAULT_PROG_TOL;
    settings.cycle_tol = DAQP_DEFAULT_CYCLE_TOL;
    settings.iter_limit = PDB_QP_MAX_ITER;
    settings.fval_bound = DAQP_INF;
    settings.eps_prox = 0.0;   /* H = 2 s I is positive definite: no proximal term */
    settings.eta_prox = DAQP_DEFAULT_ETA;
    settings.rho_soft = DAQP_DEFAULT_RHO_SOFT;
    settings.w_soft = DAQP_DEFAULT_W_SOFT;
    settings.rel_subopt = DAQP_DEFAULT_REL_SUBOPT;
    settings.abs_subopt = DAQP_DEFAULT_ABS_SUBOPT;
    settings.sing_tol = DAQP_DEFAULT_SING_TOL;
    settings.refactor_tol = DAQP_DEFAULT_REFACTOR_TOL;
    settings.eq_reduction = DAQP_EQ_REDUCTION_OFF;
    settings.presolve = 0;

    /* the original rows, for DAQP's one-step refinement of the primal solution
     * (it only reads them; the casts drop const for its non-const fields) */
    memset(&problem, 0, sizeof problem);
    problem.n = NV;
    problem.m = NC;
    problem.ms = 0;
    problem.A = (c_float *)PDB_AQP;

    memset(&work, 0, sizeof work);
    work.qp = &problem;
    work.n = NV;
    work.m = NC;
    work.ms = 0;
    work.M = (c_float *)PDB_DAQP_M;           /* read only */
    work.scaling = (c_float *)PDB_DAQP_SCALING;
    work.RinvD = (c_float *)PDB_DAQP_RINVD;
    work.Rinv = NULL;
    work.v = NULL;                             /* no linear term */
    work.dupper = dupper;
    work.dlower = dlower;
    work.sense = sense;
    work.Mu = mu;
    work.lam = lam;
    work.lam_star = lam_star;
    work.D = d_ldl;
    work.L = l_ldl;
    work.xldl = xldl;
    work.zldl = zldl;
    work.WS = ws_ids;
    work.u = u_ldp;
    work.x = u_ldp;                            /* as DAQP lays it out: x overwrites u */
    work.xold = xold;
    work.prox_mask = prox_mask;
    work.settings = &settings;
    memset(sense, 0, sizeof sense);
    memset(u_ldp, 0, sizeof u_ldp);
    reset_daqp_workspace(&work);
    ready = 1;
}

void pdb_qp_reset(void)
{
    if (!ready) {
        setup();
    }
    memset(sense, 0, sizeof sense);
    reset_daqp_workspace(&work);
}

void pdb_qp_shift(void)
{
    /* row k of each block (amplitude, rate) at this sample is row k - 1 at the
     * next; terminal rows stay. Re-factor the shifted working set. */
    int i, kept = 0;
    int next[NC];
    if (!ready) {
        setup();
    }
    for (i = 0; i < NC; ++i) {
        next[i] = 0;
    }
    for (i = 0; i < work.n_active; ++i) {
        int id = work.WS[i], to = -1;
        if (id > 0 && id < PDB_N) {
            to = id - 1;
        } else if (id > PDB_N && id < PDB_N + PDB_N_RATE) {
            to = id - 1;
        } else if (id >= PDB_N + PDB_N_RATE) {
            to = id;
        }
        if (to >= 0) {
            next[to] = DAQP_ACTIVE | (sense[id] & DAQP_LOWER);
            ++kept;
        }
    }
    memcpy(sense, next, sizeof sense);
    reset_daqp_workspace(&work);
    if (kept > 0) {
        (void)daqp_activate_constraints(&work);
    }
}

pdb_qp_status_t pdb_qp_solve(const double *l, const double *u, double *f, int *iterations)
{
    int i, flag;
    if (!ready) {
        setup();
    }
    problem.bupper = (c_float *)u;   /* read only, by the refinement */
    problem.blower = (c_float *)l;
    for (i = 0; i < NC; ++i) {
        dupper[i] = u[i] * PDB_DAQP_SCALING[i];
        dlower[i] = l[i] * PDB_DAQP_SCALING[i];
    }
    work.reuse_ind = 0;               /* the right-hand side changed */
    flag = daqp_ldp(&work);
    *iterations = work.iterations;
    if (flag == DAQP_EXIT_OPTIMAL) {
        ldp2qp_solution(&work);       /* x = R^-1 u */
        daqp_refine_primal(&work);
        for (i = 0; i < NV; ++i) {
            if (!isfinite(work.x[i])) {
                return PDB_QP_NONFINITE;
            }
        }
        memcpy(f, work.x, NV * sizeof f[0]);
        return PDB_QP_SOLVED;
    }
    if (flag == DAQP_EXIT_ITERLIMIT) {
        return PDB_QP_MAXITER;
    }
    if (flag == DAQP_EXIT_INFEASIBLE) {
        return PDB_QP_INFEASIBLE;
    }
    return PDB_QP_FAILED;
}

int pdb_qp_set_max_iter(int max_iter)
{
    if (max_iter < 1) {
        return -1;
    }
    if (!ready) {
        setup();
    }
    settings.iter_limit = max_iter;
    return 0;
}

const char *pdb_qp_backend(void)
{
    return "daqp";
}
