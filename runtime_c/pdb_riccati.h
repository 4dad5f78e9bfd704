/*
 * pdb_riccati.h: a primal-dual interior-point QP solver for the stage-structured QP of the
 * NMPC (docs/nmpc_c.md), each Newton system solved by a Riccati recursion over the stages:
 * O(N) per iteration. The C port of python/pendubot/nmpc/riccati_ipm.py (Mehrotra
 * predictor-corrector, one factorization per iteration, cold start, the same stopping
 * tests and status codes).
 *
 *     min  sum_{k=0}^{N} 1/2 z_k' Q_k z_k + q_k' z_k
 *        + sum_{k=0}^{N-1} 1/2 R_k v_k^2 + v_k S_k z_k + r_k v_k
 *     s.t. z_{k+1} = A_k z_k + B_k v_k + b_k       k = 0..N-1
 *          Gz_k z_k + Gv_k v_k <= h_k              k = 0..N  (m_k rows; Gv_N unused)
 *          z_0 given
 *
 * nz = PDB_NMPC_NZ (5), nv = 1. Matrices row-major. Sizes are fixed at compile time by
 * pdb_nmpc_data.h (PDB_NMPC_N stages at most, PDB_NMPC_M rows a stage at most); a QP may
 * use fewer (qp->N <= PDB_NMPC_N, m_k <= PDB_NMPC_M). C99, no malloc, no printf.
 */
#ifndef PDB_RICCATI_H
#define PDB_RICCATI_H

#include <stddef.h>

#include "pdb_nmpc_data.h"

#define PDB_OCP_QP_NMAX PDB_NMPC_N
#define PDB_OCP_QP_MMAX PDB_NMPC_M
#define PDB_OCP_QP_NZ PDB_NMPC_NZ

/* The solver's outcome (the numbers of riccati_ipm.QpSolution.status). */
typedef enum {
    PDB_OCP_QP_SOLVED = 0,      /* mean complementarity <= max(tol, 1e-14 lam0) (lam0: the cold start's) and every KKT residual <= res_tol
                               times the first iterate's largest (at least 1) */
    PDB_OCP_QP_MAXITER = 1,     /* the iteration cap was reached, or complementarity fell below
                               1e-3 tol before the residuals met theirs (the rounding floor);
                               the iterate is returned */
    PDB_OCP_QP_NUMERICAL = 2,   /* a Riccati pivot R + B'PB not positive, or a non-finite iterate */
    PDB_OCP_QP_DIVERGED = 3,    /* mu above 1e12 times its start: an infeasible QP */
    PDB_OCP_QP_BADARG = 4       /* NULL pointer, N or a row count out of range, a non-finite datum */
} pdb_ocp_qp_status_t;

typedef struct {
    int N;                                          /* stages 0..N, 1 <= N <= PDB_OCP_QP_NMAX */
    int m[PDB_OCP_QP_NMAX + 1];                         /* rows of each stage */
    double Q[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ * PDB_OCP_QP_NZ];
    double q[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double R[PDB_OCP_QP_NMAX];
    double S[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];
    double r[PDB_OCP_QP_NMAX];
    double A[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ * PDB_OCP_QP_NZ];
    double B[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];
    double b[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];
    double Gz[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX * PDB_OCP_QP_NZ];
    double Gv[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double h[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
} pdb_ocp_qp_t;

/* The solution: z[0] = z_0, v[N] = 0 (no input at N), pi[k] the multiplier of the row
 * defining z_k (pi[0] = 0), lam/t the rows' multipliers and slacks (entries beyond m_k:
 * lam = 0, t = 1). */
typedef struct {
    double z[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double v[PDB_OCP_QP_NMAX + 1];
    double pi[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double lam[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double t[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    int iterations;
    int status;                                     /* pdb_ocp_qp_status_t */
} pdb_ocp_qp_sol_t;

/* Scratch of one solve (the recursions' matrices, residuals, directions). */
typedef struct {
    double P[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ * PDB_OCP_QP_NZ];
    double Se[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];
    double K[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];
    double Ri[PDB_OCP_QP_NMAX];
    double St[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double Rt[PDB_OCP_QP_NMAX + 1];
    double p[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double kff[PDB_OCP_QP_NMAX];
    double Pre[PDB_OCP_QP_NMAX][PDB_OCP_QP_NZ];     /* P_{k+1} r_e,{k+1} */
    double rv[PDB_OCP_QP_NMAX + 1];
    double rz[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double re[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double ri[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double W[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double g[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double dz[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double dv[PDB_OCP_QP_NMAX + 1];
    double dpi[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_NZ];
    double dlam[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double dt[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double rc[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double mask[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];  /* 1: a row, 0: padding */
    double tinv[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];  /* 1 / t */
    /* structure found at the start of a solve (the same math, fewer operations): */
    int aug[PDB_OCP_QP_NMAX];                   /* A_k = [A11 a; 0 1], B_k = [a; 1] (the NMPC's z, v) */
    int iz[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];   /* a row's one non-zero of Gz (-1: none, -2: dense) */
    double gz[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];/* and its value */
    /* the fast path (every stage aug, no dense row, some rows: the NMPC's QPs), branch-free
     * over all PDB_OCP_QP_MMAX rows a stage: padded rows and rows without a z entry get gzf = 0 */
    int analysed, an_N, mtot;               /* the analysis of the last pdb_ocp_qp_solve */
    int fast;
    int zi[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];   /* the row's z index (0 when none) */
    double gzf[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];
    double gvf[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];/* Gv (0: padding, stage N) */
    double hh[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX]; /* h (1: padding, so that r_i = 0 there) */
    double linv[PDB_OCP_QP_NMAX + 1][PDB_OCP_QP_MMAX];/* 1 / lam (padding: 1) */
} pdb_ocp_qp_work_t;

/* Solve qp from z0 (cold start: v = 0, z = 0 but z_0, t = max(h - G w, 1), lam = 1, or with
 * [nmpc] qp_lam_scale > 0 lam = lam0 / t, lam0 = max(1, PDB_NMPC_QP_LAM_SCALE g), g the largest
 * |q|, |r| and at least 1: the multipliers at the cost's scale) to max(tol, 1e-14 lam0)
 * tol (mean complementarity) and res_tol (largest other KKT residual) in at most max_iter
 * iterations. Returns sol->status; sol is always written (PDB_OCP_QP_BADARG: zeros). */
pdb_ocp_qp_status_t pdb_ocp_qp_solve(const pdb_ocp_qp_t *qp, const double z0[PDB_OCP_QP_NZ], double tol,
                             double res_tol, int max_iter, pdb_ocp_qp_work_t *work,
                             pdb_ocp_qp_sol_t *sol);

/* pdb_ocp_qp_solve for a QP whose constant data (N, m, Q_0..Q_{N-1}, R, S, Gz, Gv) are those
 * of the last pdb_ocp_qp_solve or pdb_ocp_qp_resolve with this work: only z0, A, B, b, q, r, h and
 * Q_N are checked for finiteness, the rows' structure is not analysed again (the stages'
 * shapes are; a work not analysed, or another N or row count: pdb_ocp_qp_solve). The same
 * iterations and results as pdb_ocp_qp_solve then. */
pdb_ocp_qp_status_t pdb_ocp_qp_resolve(const pdb_ocp_qp_t *qp, const double z0[PDB_OCP_QP_NZ], double tol,
                               double res_tol, int max_iter, pdb_ocp_qp_work_t *work,
                               pdb_ocp_qp_sol_t *sol);

size_t pdb_ocp_qp_size(void);        /* sizeof(pdb_ocp_qp_t), for bindings */
size_t pdb_ocp_qp_sol_size(void);    /* sizeof(pdb_ocp_qp_sol_t) */
size_t pdb_ocp_qp_work_size(void);   /* sizeof(pdb_ocp_qp_work_t) */

#endif /* PDB_RICCATI_H */
