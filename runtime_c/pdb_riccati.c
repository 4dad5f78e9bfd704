/*
 * pdb_riccati.c: the Riccati-based primal-dual interior-point method of pdb_riccati.h, the
 * math of python/pendubot/nmpc/riccati_ipm.py (see its docstring for the derivation):
 *
 *   residuals  r_v, r_z, r_e, r_i of the KKT system, mu = lam't / m
 *   factor     W = lam / t; Qt = Q + Gz'W Gz, St = S + Gv'W Gz, Rt = R + Gv'W Gv;
 *              backward Re = Rt + B'PB, Se = St + B'PA, K = -Se / Re, P <- Qt + A'PA + Se'K
 *   direction  g = (lam r_i - r_c) / t, linear terms r_z + Gz'g, r_v + Gv'g, offsets r_e;
 *              backward p, k; forward dv = K dz + k, dz+ = A dz + B dv + r_e, dpi = P dz + p;
 *              dlam = W G dw + g, dt = -r_i - G dw
 *   Mehrotra   predictor (r_c = lam t), sigma = (mu_aff / mu)^3, corrector
 *              (r_c = lam t + dlam_aff dt_aff - sigma mu), fraction to the boundary 0.995
 *
 * P_0 and p_0 are not formed (nothing reads them: dz_0 = 0, dpi_0 = 0).
 */
#include "pdb_riccati.h"

/* The stopping test's residual is relative to the first iterate's (the data's scale, at
 * least 1): an absolute res_tol at the rounding floor of a QP with large gradients is met
 * or missed by rounding alone (the C and the Python then part). Past mu < MU_FLOOR tol the
 * barrier weights lam / t grow past 1e13 and the iterations only amplify rounding (measured:
 * residuals from 1e-9 to 8 within 10 iterations, or a Riccati pivot lost two iterations
 * on): stop there, PDB_OCP_QP_MAXITER, the iterate returned. */
#define MU_FLOOR 1e-3

#include <math.h>
#include <string.h>

#define NZ PDB_OCP_QP_NZ
#define TOL_FLOOR 1e-14   /* riccati_ipm.TOL_FLOOR */
#ifndef PDB_NMPC_QP_LAM_SCALE   /* [nmpc] qp_lam_scale: pdb_nmpc_data.h defines it when set */
#define PDB_NMPC_QP_LAM_SCALE 0.0
#endif
#define TAU 0.995

size_t pdb_ocp_qp_size(void) { return sizeof(pdb_ocp_qp_t); }
size_t pdb_ocp_qp_sol_size(void) { return sizeof(pdb_ocp_qp_sol_t); }
size_t pdb_ocp_qp_work_size(void) { return sizeof(pdb_ocp_qp_work_t); }

static inline double dot5(const double *a, const double *b)
{
    double s = 0.0;
    int i;
    for (i = 0; i < NZ; ++i) s += a[i] * b[i];
    return s;
}

/* y = M x (M row-major NZ x NZ) */
static void mv(const double *M, const double *x, double *y)
{
    int i, j;
    for (i = 0; i < NZ; ++i) {
        double s = 0.0;
        for (j = 0; j < NZ; ++j) s += M[i * NZ + j] * x[j];
        y[i] = s;
    }
}

/* --- structure: the same products, skipping known zeros and ones -------------------------
 * aug: A = [A11 a; 0 1] (A11 4 x 4), B = [a; 1]. iz/gz: a row of Gz with one non-zero. */

/* y = A x */
static void A_mv(const double *A, int aug, const double *x, double *y)
{
    int i, j;
    const int rows = aug ? NZ - 1 : NZ;
    for (i = 0; i < rows; ++i) {
        double s = 0.0;
        for (j = 0; j < NZ; ++j) s += A[i * NZ + j] * x[j];
        y[i] = s;
    }
    if (aug) y[NZ - 1] = x[NZ - 1];
}

/* y = A' x */
static void A_mtv(const double *A, int aug, const double *x, double *y)
{
    int i, j;
    const int rows = aug ? NZ - 1 : NZ;
    for (i = 0; i < NZ; ++i) y[i] = 0.0;
    for (j = 0; j < rows; ++j) {
        const double xj = x[j];
        for (i = 0; i < NZ; ++i) y[i] += A[j * NZ + i] * xj;
    }
    if (aug) y[NZ - 1] += x[NZ - 1];
}

/* Gz_i z (row i of stage k) */
static double row_z(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_work_t *w, int k, int i, const double *z)
{
    const int iz = w->iz[k][i];
    if (iz >= 0) return w->gz[k][i] * z[iz];
    if (iz == -1) return 0.0;
    return dot5(qp->Gz[k] + i * NZ, z);
}

/* y += a Gz_i' */
static void row_axpy(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_work_t *w, int k, int i, double a, double *y)
{
    const int iz = w->iz[k][i];
    int j;
    if (iz >= 0) {
        y[iz] += w->gz[k][i] * a;
    } else if (iz == -2) {
        for (j = 0; j < NZ; ++j) y[j] += qp->Gz[k][i * NZ + j] * a;
    }
}

/* aug of every stage; 1 if it is unchanged (the last analysis's) */
static int find_aug(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    int k, j, same = 1;
    for (k = 0; k < qp->N; ++k) {
        const double *A = qp->A[k], *B = qp->B[k];
        int aug = B[NZ - 1] == 1.0 && A[(NZ - 1) * NZ + NZ - 1] == 1.0;
        for (j = 0; j < NZ - 1 && aug; ++j)
            aug = A[(NZ - 1) * NZ + j] == 0.0 && B[j] == A[j * NZ + NZ - 1];
        same &= w->aug[k] == aug;
        w->aug[k] = aug;
    }
    return same;
}

static void find_structure(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    int k, i, j;
    (void)find_aug(qp, w);
    for (k = 0; k <= qp->N; ++k)
        for (i = 0; i < qp->m[k]; ++i) {
            int nnz = 0, at = -1;
            for (j = 0; j < NZ; ++j)
                if (qp->Gz[k][i * NZ + j] != 0.0) {
                    ++nnz;
                    at = j;
                }
            w->iz[k][i] = nnz == 0 ? -1 : (nnz == 1 ? at : -2);
            w->gz[k][i] = nnz == 1 ? qp->Gz[k][i * NZ + at] : 0.0;
        }
}

/* The KKT residuals at (z, v, pi, lam, t); returns the largest |entry|, *mu the mean
 * complementarity. */
static double residuals(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_sol_t *s, pdb_ocp_qp_work_t *w,
                        int mtot, double *mu)
{
    const int N = qp->N;
    double res = 0.0, comp = 0.0;
    int k, i, j;
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        const double *z = s->z[k];
        const double vk = (k < N) ? s->v[k] : 0.0;
        double tmp[NZ], *rz = w->rz[k];
        /* rows */
        for (i = 0; i < m; ++i) {
            const double Gw = row_z(qp, w, k, i, z) + ((k < N) ? qp->Gv[k][i] * vk : 0.0);
            const double ri = Gw + s->t[k][i] - qp->h[k][i];
            w->ri[k][i] = ri;
            if (fabs(ri) > res) res = fabs(ri);
            comp += s->lam[k][i] * s->t[k][i];
        }
        /* A' pi_{k+1} (its last entry is B' pi_{k+1} when aug) */
        if (k < N) A_mtv(qp->A[k], w->aug[k], s->pi[k + 1], tmp);
        /* r_v */
        if (k < N) {
            double rv = qp->R[k] * vk + dot5(qp->S[k], z) + qp->r[k];
            for (i = 0; i < m; ++i) rv += qp->Gv[k][i] * s->lam[k][i];
            rv += w->aug[k] ? tmp[NZ - 1] : dot5(qp->B[k], s->pi[k + 1]);
            w->rv[k] = rv;
            if (fabs(rv) > res) res = fabs(rv);
        } else {
            w->rv[k] = 0.0;
        }
        /* r_z (z_0 given: 0) */
        if (k == 0) {
            for (j = 0; j < NZ; ++j) rz[j] = 0.0;
        } else {
            mv(qp->Q[k], z, rz);
            for (j = 0; j < NZ; ++j) {
                rz[j] += qp->q[k][j] - s->pi[k][j];
                if (k < N) rz[j] += qp->S[k][j] * vk + tmp[j];
            }
            for (i = 0; i < m; ++i) row_axpy(qp, w, k, i, s->lam[k][i], rz);
            for (j = 0; j < NZ; ++j)
                if (fabs(rz[j]) > res) res = fabs(rz[j]);
        }
        /* r_e: the row defining z_k */
        if (k == 0) {
            for (j = 0; j < NZ; ++j) w->re[0][j] = 0.0;
        } else {
            A_mv(qp->A[k - 1], w->aug[k - 1], s->z[k - 1], tmp);
            for (j = 0; j < NZ; ++j) {
                const double re = tmp[j] + qp->B[k - 1][j] * s->v[k - 1] + qp->b[k - 1][j] - z[j];
                w->re[k][j] = re;
                if (fabs(re) > res) res = fabs(re);
            }
        }
    }
    *mu = comp / (double)(mtot > 1 ? mtot : 1);
    return res;
}

/* Qt = Q + Gz'W Gz (k >= 1), St = S + Gv'W Gz, Rt = R + Gv'W Gv of stage k. */
static void barrier_terms(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_work_t *w, int k, double *Qt,
                          double *St, double *Rt)
{
    const int m = qp->m[k];
    int l, i, j;
    memcpy(Qt, qp->Q[k], NZ * NZ * sizeof *Qt);
    if (k < qp->N) {
        memcpy(St, qp->S[k], NZ * sizeof *St);
        *Rt = qp->R[k];
    }
    for (l = 0; l < m; ++l) {
        const double W = w->W[k][l];
        const int iz = w->iz[k][l];
        if (k < qp->N) {
            const double gv = qp->Gv[k][l];
            row_axpy(qp, w, k, l, gv * W, St);
            *Rt += gv * W * gv;
        }
        if (iz >= 0) {
            Qt[iz * NZ + iz] += w->gz[k][l] * W * w->gz[k][l];
        } else if (iz == -2) {
            const double *g = qp->Gz[k] + l * NZ;
            for (i = 0; i < NZ; ++i)
                for (j = 0; j < NZ; ++j) Qt[i * NZ + j] += g[i] * W * g[j];
        }
    }
}

/* The backward recursion's matrices for the weights W = lam / t. 0 on success, -1 when a
 * pivot Re is not positive. */
static int factor(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    const int N = qp->N;
    double Qt[NZ * NZ], PA[NZ * NZ], PB[NZ], St[NZ], Rt = 0.0, BPA[NZ];
    int k, i, j, l;
    barrier_terms(qp, w, N, w->P[N], St, &Rt);
    for (k = N - 1; k >= 0; --k) {
        const double *A = qp->A[k], *B = qp->B[k], *Pn = w->P[k + 1];
        double Re, Ri;
        barrier_terms(qp, w, k, Qt, St, &Rt);
        if (w->aug[k]) {
            /* PA = P A: A's last row e_5', its last column a = B[0..3] */
            for (i = 0; i < NZ; ++i) {
                const double *Pi = Pn + i * NZ;
                for (j = 0; j < NZ; ++j) {
                    double s = 0.0;
                    for (l = 0; l < NZ - 1; ++l) s += Pi[l] * A[l * NZ + j];
                    PA[i * NZ + j] = s;
                }
                PA[i * NZ + NZ - 1] += Pi[NZ - 1];
            }
            /* B'PA (= the last row of A'PA); PB = PA's last column, B'PB = BPA[4] */
            for (j = 0; j < NZ; ++j) {
                double s = PA[(NZ - 1) * NZ + j];
                for (l = 0; l < NZ - 1; ++l) s += B[l] * PA[l * NZ + j];
                BPA[j] = s;
            }
            Re = Rt + BPA[NZ - 1];
        } else {
            for (i = 0; i < NZ; ++i) {
                double sb = 0.0;
                for (j = 0; j < NZ; ++j) {
                    double s = 0.0;
                    for (l = 0; l < NZ; ++l) s += Pn[i * NZ + l] * A[l * NZ + j];
                    PA[i * NZ + j] = s;
                    sb += Pn[i * NZ + j] * B[j];
                }
                PB[i] = sb;
            }
            for (j = 0; j < NZ; ++j) {
                double s = 0.0;
                for (l = 0; l < NZ; ++l) s += B[l] * PA[l * NZ + j];
                BPA[j] = s;
            }
            Re = Rt + dot5(B, PB);
        }
        if (!(Re > 0.0)) return -1;
        mv(Pn, w->re[k + 1], w->Pre[k]);   /* P_{k+1} r_e: the same in both directions */
        Ri = 1.0 / Re;
        for (j = 0; j < NZ; ++j) {
            const double sj = St[j] + BPA[j];
            w->Se[k][j] = sj;
            w->K[k][j] = -Ri * sj;
        }
        w->Ri[k] = Ri;
        if (k > 0) {   /* P_k = Qt + A'PA + Se'K, symmetric: the upper triangle, mirrored */
            double *P = w->P[k];
            const int rows = w->aug[k] ? NZ - 1 : NZ;
            for (i = 0; i < NZ; ++i)
                for (j = i; j < NZ; ++j) {
                    double s = 0.0;
                    if (i < rows) {          /* aug: A's last row is e_5', 0 for i < 4 */
                        for (l = 0; l < rows; ++l) s += A[l * NZ + i] * PA[l * NZ + j];
                    } else {
                        s = BPA[j];                /* aug, i = 4: row 4 of A'PA is B'PA */
                    }
                    s += Qt[i * NZ + j] + w->Se[k][i] * w->K[k][j];
                    P[i * NZ + j] = s;
                    P[j * NZ + i] = s;
                }
        }
    }
    return 0;
}

/* dlam, dt of stage k's rows for its dz_k, dv_k. */
static void row_steps(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w, int k)
{
    const int m = qp->m[k];
    int i;
    for (i = 0; i < m; ++i) {
        const double Gdw = row_z(qp, w, k, i, w->dz[k]) +
                           ((k < qp->N) ? qp->Gv[k][i] * w->dv[k] : 0.0);
        w->dlam[k][i] = w->W[k][i] * Gdw + w->g[k][i];
        w->dt[k][i] = -w->ri[k][i] - Gdw;
    }
}

/* qt_k = r_z,k + Gz_k' g_k into q */
static void linear_z(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w, int k, double *q)
{
    int i, j;
    for (j = 0; j < NZ; ++j) q[j] = w->rz[k][j];
    for (i = 0; i < qp->m[k]; ++i) row_axpy(qp, w, k, i, w->g[k][i], q);
}

/* The Newton direction for the complementarity residual rc: g = (lam r_i - rc) / t, the
 * backward pass for the linear terms (r_z + Gz'g, r_v + Gv'g), the forward pass with each
 * stage's dlam, dt (and dpi = P dz + p when asked: the corrector's; the predictor's is not
 * used). */
static void direction(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_sol_t *s, pdb_ocp_qp_work_t *w,
                      double rc[][PDB_OCP_QP_MMAX], int with_dpi)
{
    const int N = qp->N;
    double Pb[NZ], tmp[NZ], qt[NZ];
    int k, i, j;
    {   /* flat over the padded rows: lam = 0, r_i = 0, rc = 0, t = 1 there give 0 */
        const int n = (N + 1) * PDB_OCP_QP_MMAX;
        const double *lam = &s->lam[0][0], *ri = &w->ri[0][0], *ti = &w->tinv[0][0];
        const double *c = &rc[0][0];
        double *g = &w->g[0][0];
        for (i = 0; i < n; ++i) g[i] = (lam[i] * ri[i] - c[i]) * ti[i];
    }
    /* backward */
    linear_z(qp, w, N, w->p[N]);
    for (k = N - 1; k >= 0; --k) {
        double kk, BPb, rt = w->rv[k];
        for (i = 0; i < qp->m[k]; ++i) rt += qp->Gv[k][i] * w->g[k][i];
        for (j = 0; j < NZ; ++j) Pb[j] = w->Pre[k][j] + w->p[k + 1][j];
        if (w->aug[k]) {             /* B'Pb is the last entry of A'Pb */
            A_mtv(qp->A[k], 1, Pb, tmp);
            BPb = tmp[NZ - 1];
        } else {
            if (k > 0) A_mtv(qp->A[k], 0, Pb, tmp);
            BPb = dot5(qp->B[k], Pb);
        }
        kk = -w->Ri[k] * (rt + BPb);
        w->kff[k] = kk;
        if (k > 0) {
            linear_z(qp, w, k, qt);
            for (j = 0; j < NZ; ++j) w->p[k][j] = qt[j] + tmp[j] + w->Se[k][j] * kk;
        }
    }
    /* forward */
    for (j = 0; j < NZ; ++j) {
        w->dz[0][j] = 0.0;
        w->dpi[0][j] = 0.0;
    }
    for (k = 0; k < N; ++k) {
        const double dv = dot5(w->K[k], w->dz[k]) + w->kff[k];
        w->dv[k] = dv;
        row_steps(qp, w, k);
        if (with_dpi && k > 0) {
            mv(w->P[k], w->dz[k], tmp);
            for (j = 0; j < NZ; ++j) w->dpi[k][j] = tmp[j] + w->p[k][j];
        }
        A_mv(qp->A[k], w->aug[k], w->dz[k], tmp);
        for (j = 0; j < NZ; ++j) w->dz[k + 1][j] = tmp[j] + qp->B[k][j] * dv + w->re[k + 1][j];
    }
    w->dv[N] = 0.0;
    row_steps(qp, w, N);
    if (with_dpi) {
        mv(w->P[N], w->dz[N], tmp);
        for (j = 0; j < NZ; ++j) w->dpi[N][j] = tmp[j] + w->p[N][j];
    }
}

/* The largest a with t + a dt >= 0 and lam + a dlam >= 0 over n entries (HUGE_VAL: any;
 * padded rows have dt = dlam = 0): *at for t, *al for lam. */
static void max_steps(const double *t, const double *dt, const double *lam, const double *dlam,
                      int n, double *at, double *al)
{
    double a1 = HUGE_VAL, a2 = HUGE_VAL;
    int i;
    for (i = 0; i < n; ++i) {   /* branch-free (vectorizes): the ratios of the negative ones */
        const int n1 = dt[i] < 0.0, n2 = dlam[i] < 0.0;
        const double c1 = -t[i] / (n1 ? dt[i] : -1.0);
        const double c2 = -lam[i] / (n2 ? dlam[i] : -1.0);
        const double d1 = n1 ? c1 : HUGE_VAL, d2 = n2 ? c2 : HUGE_VAL;
        a1 = d1 < a1 ? d1 : a1;
        a2 = d2 < a2 ? d2 : a2;
    }
    *at = a1;
    *al = a2;
}

static double min3(double a, double b, double c)
{
    double r = a < b ? a : b;
    return r < c ? r : c;
}

/* 1 if any of a[0..n) is a NaN or an infinity (x - x is NaN exactly then). */
static int any_nonfinite(const double *a, int n)
{
    int i, bad = 0;
    for (i = 0; i < n; ++i) bad |= (a[i] - a[i]) != 0.0;
    return bad;
}

static int bad_data(const pdb_ocp_qp_t *qp, const double *z0)
{
    const int N = qp->N;
    int k, bad;
    if (N < 1 || N > PDB_OCP_QP_NMAX) return 1;
    for (k = 0; k <= N; ++k)
        if (qp->m[k] < 0 || qp->m[k] > PDB_OCP_QP_MMAX) return 1;
    bad = any_nonfinite(z0, NZ);
    bad |= any_nonfinite(&qp->Q[0][0], (N + 1) * NZ * NZ);
    bad |= any_nonfinite(&qp->q[0][0], (N + 1) * NZ);
    bad |= any_nonfinite(qp->R, N) | any_nonfinite(qp->r, N);
    bad |= any_nonfinite(&qp->S[0][0], N * NZ) | any_nonfinite(&qp->B[0][0], N * NZ);
    bad |= any_nonfinite(&qp->b[0][0], N * NZ) | any_nonfinite(&qp->A[0][0], N * NZ * NZ);
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        bad |= any_nonfinite(qp->Gz[k], m * NZ) | any_nonfinite(qp->h[k], m);
        if (k < N) bad |= any_nonfinite(qp->Gv[k], m);
    }
    return bad;
}

/* --- the fast path: the NMPC's QPs ---------------------------------------------------------
 * Every stage augmented (A = [A11 a; 0 1], B = [a; 1]), every row of Gz with at most one
 * non-zero, some rows. The same math as above in fixed-size, branch-free loops (over all
 * PDB_OCP_QP_MMAX rows of a stage, the padded ones inert: gzf = gvf = 0, h = 1, t = 1, lam = 0),
 * with fewer passes: the factorization and the predictor's backward pass are one sweep, the
 * step lengths are found in the forward sweeps, the predictor's dz, dv and p are not stored.
 * A z + B v is formed as A[:, 0:4] x + a (z_4 + v). */
#define MM PDB_OCP_QP_MMAX
#define UNROLL _Pragma("GCC unroll 8")

static int fast_structure(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w, int mtot)
{
    int k, i;
    if (mtot == 0) return 0;
    for (k = 0; k < qp->N; ++k)
        if (!w->aug[k]) return 0;
    for (k = 0; k <= qp->N; ++k)
        for (i = 0; i < MM; ++i) {
            const int real = i < qp->m[k];
            if (real && w->iz[k][i] == -2) return 0;
            w->zi[k][i] = (real && w->iz[k][i] >= 0) ? w->iz[k][i] : 0;
            w->gzf[k][i] = (real && w->iz[k][i] >= 0) ? w->gz[k][i] : 0.0;
            w->gvf[k][i] = (real && k < qp->N) ? qp->Gv[k][i] : 0.0;
        }
    return 1;
}

/* y = A z + B v = A[:, 0:4] z[0:4] + a (z_4 + v) (rows 0..3), z_4 + v */
static inline void fast_Azv(const double *A, const double *z, double v, double *y)
{
    const double u = z[NZ - 1] + v;
    int i, j;
    UNROLL
    for (i = 0; i < NZ - 1; ++i) {
        double s = A[i * NZ + NZ - 1] * u;
        UNROLL
        for (j = 0; j < NZ - 1; ++j) s += A[i * NZ + j] * z[j];
        y[i] = s;
    }
    y[NZ - 1] = u;
}

/* y = A' x */
static inline void fast_Atx(const double *A, const double *x, double *y)
{
    int i, j;
    UNROLL
    for (j = 0; j < NZ; ++j) y[j] = A[j] * x[0];
    UNROLL
    for (i = 1; i < NZ - 1; ++i) {
        UNROLL
        for (j = 0; j < NZ; ++j) y[j] += A[i * NZ + j] * x[i];
    }
    y[NZ - 1] += x[NZ - 1];
}

static inline void fast_mv(const double *M, const double *x, double *y)
{
    int i, j;
    UNROLL
    for (i = 0; i < NZ; ++i) {
        double s = M[i * NZ] * x[0];
        UNROLL
        for (j = 1; j < NZ; ++j) s += M[i * NZ + j] * x[j];
        y[i] = s;
    }
}

static double fast_residuals(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_sol_t *s, pdb_ocp_qp_work_t *w,
                             int mtot, double *mu)
{
    const int N = qp->N;
    double res = 0.0, comp = 0.0;
    int k, i, j;
    for (j = 0; j < NZ; ++j) {
        w->rz[0][j] = 0.0;
        w->re[0][j] = 0.0;
    }
    for (k = 0; k <= N; ++k) {
        const double *z = s->z[k], *lam = s->lam[k], *t = s->t[k];
        const double vk = (k < N) ? s->v[k] : 0.0;
        double At[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0}, rz[NZ], gvlam = 0.0;
        double glam[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0};
        UNROLL
        for (i = 0; i < MM; ++i) {
            const double gz = w->gzf[k][i], gv = w->gvf[k][i];
            const int zi = w->zi[k][i];
            const double ri = gz * z[zi] + gv * vk + t[i] - w->hh[k][i];
            w->ri[k][i] = ri;
            res = fabs(ri) > res ? fabs(ri) : res;
            comp += lam[i] * t[i];
            glam[zi] += gz * lam[i];
            gvlam += gv * lam[i];
        }
        if (k < N) {
            const double *A = qp->A[k];
            double rv, y[NZ];
            fast_Atx(A, s->pi[k + 1], At);
            rv = qp->R[k] * vk + dot5(qp->S[k], z) + qp->r[k] + gvlam + At[NZ - 1];
            w->rv[k] = rv;
            res = fabs(rv) > res ? fabs(rv) : res;
            /* r_e of the row defining z_{k+1} */
            fast_Azv(A, z, vk, y);
            UNROLL
            for (j = 0; j < NZ; ++j) {
                const double re = y[j] + qp->b[k][j] - s->z[k + 1][j];
                w->re[k + 1][j] = re;
                res = fabs(re) > res ? fabs(re) : res;
            }
        } else {
            w->rv[k] = 0.0;
        }
        if (k > 0) {
            fast_mv(qp->Q[k], z, rz);
            UNROLL
            for (j = 0; j < NZ; ++j) {
                double r = rz[j] + qp->q[k][j] - s->pi[k][j] + glam[j];
                if (k < N) r += qp->S[k][j] * vk + At[j];
                w->rz[k][j] = r;
                res = fabs(r) > res ? fabs(r) : res;
            }
        }
    }
    *mu = comp / (double)(mtot > 1 ? mtot : 1);
    return res;
}

/* The factorization for W (stored: P_k, Se_k, K_k, Ri_k, Pre_k) and the predictor's backward
 * pass for its g (w->g), kff into w->kff. 0, or -1 at a pivot not positive. */
static int fast_factor_pred(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    const int N = qp->N;
    double pn[NZ];
    int k, i, j, l;
    {   /* stage N: P_N = Q_N + Gz'W Gz, p_N = r_z + Gz'g */
        double *P = w->P[N];
        memcpy(P, qp->Q[N], sizeof w->P[N]);
        for (j = 0; j < NZ; ++j) pn[j] = w->rz[N][j];
        UNROLL
        for (i = 0; i < MM; ++i) {
            const double gz = w->gzf[N][i];
            const int zi = w->zi[N][i];
            P[zi * NZ + zi] += gz * w->W[N][i] * gz;
            pn[zi] += gz * w->g[N][i];
        }
    }
    for (k = N - 1; k >= 0; --k) {
        const double *A = qp->A[k], *Pn = w->P[k + 1], *re = w->re[k + 1];
        double dQ[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0}, St[NZ], qt[NZ], Rt = qp->R[k], rt = w->rv[k];
        double PA[NZ * NZ], BPA[NZ], Pb[NZ], tmp[NZ], Re, Ri, kk;
        for (j = 0; j < NZ; ++j) {
            St[j] = qp->S[k][j];
            qt[j] = w->rz[k][j];
        }
        UNROLL
        for (i = 0; i < MM; ++i) {
            const double gz = w->gzf[k][i], gv = w->gvf[k][i], Wi = w->W[k][i], gi = w->g[k][i];
            const int zi = w->zi[k][i];
            dQ[zi] += gz * Wi * gz;
            St[zi] += gz * (gv * Wi);
            Rt += gv * Wi * gv;
            qt[zi] += gz * gi;
            rt += gv * gi;
        }
        /* PA = P A (A's last row e_5'), B'PA = a'PA[0:4] + PA[4] */
        UNROLL
        for (i = 0; i < NZ; ++i) {
            const double *Pi = Pn + i * NZ;
            UNROLL
            for (j = 0; j < NZ; ++j) {
                double s = Pi[0] * A[j];
                UNROLL
                for (l = 1; l < NZ - 1; ++l) s += Pi[l] * A[l * NZ + j];
                PA[i * NZ + j] = s;
            }
            PA[i * NZ + NZ - 1] += Pi[NZ - 1];
        }
        UNROLL
        for (j = 0; j < NZ; ++j) {
            double s = PA[(NZ - 1) * NZ + j];
            UNROLL
            for (l = 0; l < NZ - 1; ++l) s += A[l * NZ + NZ - 1] * PA[l * NZ + j];
            BPA[j] = s;
        }
        Re = Rt + BPA[NZ - 1];
        if (!(Re > 0.0)) return -1;
        Ri = 1.0 / Re;
        fast_mv(Pn, re, w->Pre[k]);
        UNROLL
        for (j = 0; j < NZ; ++j) {
            const double sj = St[j] + BPA[j];
            w->Se[k][j] = sj;
            w->K[k][j] = -Ri * sj;
            Pb[j] = w->Pre[k][j] + pn[j];
        }
        w->Ri[k] = Ri;
        fast_Atx(A, Pb, tmp);
        kk = -Ri * (rt + tmp[NZ - 1]);
        w->kff[k] = kk;
        if (k > 0) {   /* P_k = Qt + A'PA + Se'K (upper triangle, mirrored); p_k */
            double *P = w->P[k];
            const double *Q = qp->Q[k], *Se = w->Se[k], *K = w->K[k];
            UNROLL
            for (i = 0; i < NZ - 1; ++i) {
                UNROLL
                for (j = i; j < NZ; ++j) {
                    double s = A[i] * PA[j];
                    UNROLL
                    for (l = 1; l < NZ - 1; ++l) s += A[l * NZ + i] * PA[l * NZ + j];
                    s += Q[i * NZ + j] + Se[i] * K[j];
                    if (i == j) s += dQ[i];
                    P[i * NZ + j] = s;
                    P[j * NZ + i] = s;
                }
            }
            P[NZ * NZ - 1] = BPA[NZ - 1] + Q[NZ * NZ - 1] + Se[NZ - 1] * K[NZ - 1] + dQ[NZ - 1];
            UNROLL
            for (j = 0; j < NZ; ++j) pn[j] = qt[j] + tmp[j] + Se[j] * kk;
        }
    }
    return 0;
}

/* The corrector's backward pass for its g (the factorization's matrices given): kff, p. */
static void fast_back(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    const int N = qp->N;
    int k, i, j;
    {
        double *p = w->p[N];
        for (j = 0; j < NZ; ++j) p[j] = w->rz[N][j];
        UNROLL
        for (i = 0; i < MM; ++i) p[w->zi[N][i]] += w->gzf[N][i] * w->g[N][i];
    }
    for (k = N - 1; k >= 0; --k) {
        double qt[NZ], Pb[NZ], tmp[NZ], rt = w->rv[k], kk;
        for (j = 0; j < NZ; ++j) qt[j] = w->rz[k][j];
        UNROLL
        for (i = 0; i < MM; ++i) {
            const double gi = w->g[k][i];
            qt[w->zi[k][i]] += w->gzf[k][i] * gi;
            rt += w->gvf[k][i] * gi;
        }
        UNROLL
        for (j = 0; j < NZ; ++j) Pb[j] = w->Pre[k][j] + w->p[k + 1][j];
        fast_Atx(qp->A[k], Pb, tmp);
        kk = -w->Ri[k] * (rt + tmp[NZ - 1]);
        w->kff[k] = kk;
        if (k > 0) {
            UNROLL
            for (j = 0; j < NZ; ++j) w->p[k][j] = qt[j] + tmp[j] + w->Se[k][j] * kk;
        }
    }
}

/* The forward pass: dv, dz (stored, with dpi = P dz + p, when corr), each row's dlam, dt,
 * and the step lengths to the boundary (*at for t, *al for lam; HUGE_VAL: any). */
static void fast_forward(const pdb_ocp_qp_t *qp, const pdb_ocp_qp_sol_t *s, pdb_ocp_qp_work_t *w, int corr,
                         double *at, double *al)
{
    const int N = qp->N;
    double dz[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0}, m1 = 0.0, m2 = 0.0;
    int k, i, j;
    (void)s;
    for (k = 0; k <= N; ++k) {
        const double dv = (k < N) ? dot5(w->K[k], dz) + w->kff[k] : 0.0;
        const double *ti = w->tinv[k], *li = w->linv[k];
        UNROLL
        for (i = 0; i < MM; ++i) {
            const double Gdw = w->gzf[k][i] * dz[w->zi[k][i]] + w->gvf[k][i] * dv;
            const double dl = w->W[k][i] * Gdw + w->g[k][i];
            const double dtt = -w->ri[k][i] - Gdw;
            const double r1 = -dtt * ti[i], r2 = -dl * li[i];
            w->dlam[k][i] = dl;
            w->dt[k][i] = dtt;
            m1 = r1 > m1 ? r1 : m1;
            m2 = r2 > m2 ? r2 : m2;
        }
        if (corr) {
            for (j = 0; j < NZ; ++j) w->dz[k][j] = dz[j];
            w->dv[k] = dv;
            if (k > 0) {
                double Pdz[NZ];
                fast_mv(w->P[k], dz, Pdz);
                UNROLL
                for (j = 0; j < NZ; ++j) w->dpi[k][j] = Pdz[j] + w->p[k][j];
            }
        }
        if (k < N) {
            double y[NZ];
            fast_Azv(qp->A[k], dz, dv, y);
            UNROLL
            for (j = 0; j < NZ; ++j) dz[j] = y[j] + w->re[k + 1][j];
        }
    }
    *at = m1 > 0.0 ? 1.0 / m1 : HUGE_VAL;
    *al = m2 > 0.0 ? 1.0 / m2 : HUGE_VAL;
}

/* The IPM of pdb_ocp_qp_solve on the fast path (the same iterations, tests and statuses). */
static int fast_ipm(const pdb_ocp_qp_t *qp, pdb_ocp_qp_sol_t *s, pdb_ocp_qp_work_t *w, int mtot,
                    double tol, double res_tol, int max_iter, int *iters)
{
    const int N = qp->N, n = (N + 1) * MM, nzv = (N + 1) * NZ;
    double *lam = &s->lam[0][0], *t = &s->t[0][0], *dlam = &w->dlam[0][0], *dt = &w->dt[0][0];
    double *W = &w->W[0][0], *mask = &w->mask[0][0], *tinv = &w->tinv[0][0];
    double *g = &w->g[0][0], *ri = &w->ri[0][0], *linv = &w->linv[0][0];
    double mu0 = 1.0, rscale = 1.0;
    int it, i, status = PDB_OCP_QP_MAXITER;
    for (i = 0; i < NZ; ++i) {
        w->dz[0][i] = 0.0;
        w->dpi[0][i] = 0.0;
    }
    w->dv[N] = 0.0;
    for (it = 0; it <= max_iter; ++it) {
        double mu, res, a, a_aff, mu_aff = 0.0, sigma, at, al, *z, *pi, *dz, *dpi;
        int finite = 1;
        res = fast_residuals(qp, s, w, mtot, &mu);
        if (it == 0) {
            mu0 = mu > 1.0 ? mu : 1.0;
            rscale = res > 1.0 ? res : 1.0;
        }
        if (res <= res_tol * rscale && mu <= tol) {
            status = PDB_OCP_QP_SOLVED;
            break;
        }
        if (mtot > 0 && mu < MU_FLOOR * tol) break;   /* past the rounding floor: PDB_OCP_QP_MAXITER */
        if (mu > 1e12 * mu0) {
            status = PDB_OCP_QP_DIVERGED;
            break;
        }
        if (it == max_iter) break;
        /* W = lam / t, the predictor's g = (lam r_i - lam t) / t */
        for (i = 0; i < n; ++i) {
            tinv[i] = 1.0 / t[i];
            linv[i] = 1.0 / (lam[i] + (1.0 - mask[i]));   /* padded: lam = 0, 1 / 1 */
            W[i] = lam[i] * tinv[i];
            g[i] = (lam[i] * ri[i] - lam[i] * t[i]) * tinv[i];
        }
        if (fast_factor_pred(qp, w) != 0) {
            status = PDB_OCP_QP_NUMERICAL;
            break;
        }
        fast_forward(qp, s, w, 0, &at, &al);
        a_aff = min3(1.0, at, al);
        for (i = 0; i < n; ++i) mu_aff += (lam[i] + a_aff * dlam[i]) * (t[i] + a_aff * dt[i]);
        mu_aff /= (double)mtot;
        sigma = (mu > 0.0) ? (mu_aff / mu) * (mu_aff / mu) * (mu_aff / mu) : 0.0;
        /* the corrector: r_c = lam t + dlam_aff dt_aff - sigma mu (not on padded rows) */
        for (i = 0; i < n; ++i) {
            const double rc = (lam[i] * t[i] + dlam[i] * dt[i] - sigma * mu) * mask[i];
            g[i] = (lam[i] * ri[i] - rc) * tinv[i];
        }
        fast_back(qp, w);
        fast_forward(qp, s, w, 1, &at, &al);
        a = min3(1.0, TAU * at, TAU * al);
        z = &s->z[0][0];
        pi = &s->pi[0][0];
        dz = &w->dz[0][0];
        dpi = &w->dpi[0][0];
        for (i = 0; i < nzv; ++i) {
            z[i] += a * dz[i];
            pi[i] += a * dpi[i];
            finite &= isfinite(z[i]) != 0;
        }
        for (i = 0; i <= N; ++i) {
            s->v[i] += a * w->dv[i];
            finite &= isfinite(s->v[i]) != 0;
        }
        for (i = 0; i < n; ++i) {
            t[i] += a * dt[i];
            lam[i] += a * dlam[i];
        }
        if (!finite) {
            status = PDB_OCP_QP_NUMERICAL;
            break;
        }
    }
    *iters = it > max_iter ? max_iter : it;
    return status;
}

/* The structure of qp's constant data: aug, the rows' entries, the padding's mask, the
 * fast path's arrays; remembered for pdb_ocp_qp_resolve. */
static void analyse(const pdb_ocp_qp_t *qp, pdb_ocp_qp_work_t *w)
{
    int k, i, mtot = 0;
    find_structure(qp, w);
    for (k = 0; k <= qp->N; ++k) {
        mtot += qp->m[k];
        for (i = 0; i < PDB_OCP_QP_MMAX; ++i) w->mask[k][i] = i < qp->m[k] ? 1.0 : 0.0;
    }
    w->mtot = mtot;
    w->fast = fast_structure(qp, w, mtot);
    w->an_N = qp->N;
    w->analysed = 1;
}

/* The data pdb_ocp_qp_resolve takes as changed: z0, A, B, b, q, r, h, Q_N (1: one not finite). */
static int bad_varying(const pdb_ocp_qp_t *qp, const double *z0)
{
    const int N = qp->N;
    int k, bad;
    bad = any_nonfinite(z0, NZ) | any_nonfinite(qp->Q[N], NZ * NZ);
    bad |= any_nonfinite(&qp->q[0][0], (N + 1) * NZ) | any_nonfinite(qp->r, N);
    bad |= any_nonfinite(&qp->B[0][0], N * NZ) | any_nonfinite(&qp->b[0][0], N * NZ);
    bad |= any_nonfinite(&qp->A[0][0], N * NZ * NZ);
    for (k = 0; k <= N; ++k) bad |= any_nonfinite(qp->h[k], qp->m[k]);
    return bad;
}

static int solve_core(const pdb_ocp_qp_t *qp, const double *z0, double tol, double res_tol,
                      int max_iter, pdb_ocp_qp_work_t *w, pdb_ocp_qp_sol_t *s);

pdb_ocp_qp_status_t pdb_ocp_qp_solve(const pdb_ocp_qp_t *qp, const double z0[PDB_OCP_QP_NZ], double tol,
                             double res_tol, int max_iter, pdb_ocp_qp_work_t *w,
                             pdb_ocp_qp_sol_t *s)
{
    if (s == NULL) return PDB_OCP_QP_BADARG;
    memset(s, 0, sizeof *s);
    if (w != NULL) w->analysed = 0;
    if (qp == NULL || z0 == NULL || w == NULL || max_iter < 0 || bad_data(qp, z0)) {
        s->status = PDB_OCP_QP_BADARG;
        return PDB_OCP_QP_BADARG;
    }
    analyse(qp, w);
    return (pdb_ocp_qp_status_t)solve_core(qp, z0, tol, res_tol, max_iter, w, s);
}

pdb_ocp_qp_status_t pdb_ocp_qp_resolve(const pdb_ocp_qp_t *qp, const double z0[PDB_OCP_QP_NZ], double tol,
                               double res_tol, int max_iter, pdb_ocp_qp_work_t *w,
                               pdb_ocp_qp_sol_t *s)
{
    int k, mtot = 0;
    if (s == NULL || qp == NULL || w == NULL || !w->analysed || w->an_N != qp->N)
        return pdb_ocp_qp_solve(qp, z0, tol, res_tol, max_iter, w, s);
    for (k = 0; k <= qp->N; ++k) {
        if (qp->m[k] < 0 || qp->m[k] > PDB_OCP_QP_MMAX)
            return pdb_ocp_qp_solve(qp, z0, tol, res_tol, max_iter, w, s);
        mtot += qp->m[k];
    }
    if (mtot != w->mtot) return pdb_ocp_qp_solve(qp, z0, tol, res_tol, max_iter, w, s);
    memset(s, 0, sizeof *s);
    if (z0 == NULL || max_iter < 0 || bad_varying(qp, z0)) {
        s->status = PDB_OCP_QP_BADARG;
        return PDB_OCP_QP_BADARG;
    }
    if (!find_aug(qp, w)) analyse(qp, w);        /* another stage shape: its fast path anew */
    return (pdb_ocp_qp_status_t)solve_core(qp, z0, tol, res_tol, max_iter, w, s);
}

/* The cold start and the iterations (qp checked, w analysed; s zeroed). */
static int solve_core(const pdb_ocp_qp_t *qp, const double *z0, double tol, double res_tol,
                      int max_iter, pdb_ocp_qp_work_t *w, pdb_ocp_qp_sol_t *s)
{
    int N, n, k, i, j, it, mtot = w->mtot, status = PDB_OCP_QP_MAXITER;
    double mu0 = 1.0, rscale = 1.0, g = 1.0, lam0;
    double *lam, *t, *dlam, *dt, *W, *rc, *mask, *tinv;
    N = qp->N;
    n = (N + 1) * PDB_OCP_QP_MMAX;      /* the rows' vectors, flat, padded to PDB_OCP_QP_MMAX a stage */
    lam = &s->lam[0][0];
    t = &s->t[0][0];
    dlam = &w->dlam[0][0];
    dt = &w->dt[0][0];
    W = &w->W[0][0];
    rc = &w->rc[0][0];
    mask = &w->mask[0][0];
    tinv = &w->tinv[0][0];
    /* padded rows stay inert: lam = 0, t = 1, every row vector 0 */
    memset(w->ri, 0, (size_t)n * sizeof *dt);
    memset(w->dlam, 0, (size_t)n * sizeof *dt);
    memset(w->dt, 0, (size_t)n * sizeof *dt);
    /* cold start; the multipliers at PDB_NMPC_QP_LAM_SCALE of the cost's gradient (riccati_ipm.solve) */
    for (j = 0; j < NZ; ++j) s->z[0][j] = z0[j];
    for (k = 0; PDB_NMPC_QP_LAM_SCALE > 0.0 && k <= N; ++k) {   /* g only read when scaled */
        for (j = 0; j < NZ; ++j) g = fabs(qp->q[k][j]) > g ? fabs(qp->q[k][j]) : g;
        if (k < N) g = fabs(qp->r[k]) > g ? fabs(qp->r[k]) : g;
    }
    lam0 = PDB_NMPC_QP_LAM_SCALE * g > 1.0 ? PDB_NMPC_QP_LAM_SCALE * g : 1.0;
    /* complementarity below 1e-14 of the multipliers' scale is rounding (riccati_ipm.TOL_FLOOR) */
    if (tol < TOL_FLOOR * lam0) tol = TOL_FLOOR * lam0;
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        for (i = 0; i < PDB_OCP_QP_MMAX; ++i) {
            if (i < m) {
                const double slack = qp->h[k][i] - row_z(qp, w, k, i, s->z[k]);
                s->t[k][i] = slack > 1.0 ? slack : 1.0;
                s->lam[k][i] = PDB_NMPC_QP_LAM_SCALE > 0.0 ? lam0 / s->t[k][i] : 1.0;
                w->hh[k][i] = qp->h[k][i];
            } else {
                s->t[k][i] = 1.0;
                w->hh[k][i] = 1.0;
            }
        }
    }
    if (w->fast) {
        status = fast_ipm(qp, s, w, mtot, tol, res_tol, max_iter, &it);
        s->iterations = it;
        s->status = status;
        return status;
    }
    for (it = 0; it <= max_iter; ++it) {
        double mu, res, a;
        res = residuals(qp, s, w, mtot, &mu);
        if (it == 0) {
            mu0 = mu > 1.0 ? mu : 1.0;
            rscale = res > 1.0 ? res : 1.0;
        }
        if (res <= res_tol * rscale && mu <= tol) {
            status = PDB_OCP_QP_SOLVED;
            break;
        }
        if (mtot > 0 && mu < MU_FLOOR * tol) break;   /* past the rounding floor: PDB_OCP_QP_MAXITER */
        if (mu > 1e12 * mu0) {
            status = PDB_OCP_QP_DIVERGED;
            break;
        }
        if (it == max_iter) break;
        for (i = 0; i < n; ++i) {   /* 1 / t once an iteration (both directions use it) */
            tinv[i] = 1.0 / t[i];
            W[i] = lam[i] * tinv[i];
        }
        if (factor(qp, w) != 0) {
            status = PDB_OCP_QP_NUMERICAL;
            break;
        }
        /* predictor: rc = lam t */
        for (i = 0; i < n; ++i) rc[i] = lam[i] * t[i];
        direction(qp, s, w, w->rc, mtot == 0);
        if (mtot > 0) {
            double a_aff, mu_aff = 0.0, sigma, at, al;
            max_steps(t, dt, lam, dlam, n, &at, &al);
            a_aff = min3(1.0, at, al);
            for (i = 0; i < n; ++i) mu_aff += (lam[i] + a_aff * dlam[i]) * (t[i] + a_aff * dt[i]);
            mu_aff /= (double)mtot;
            sigma = (mu > 0.0) ? (mu_aff / mu) * (mu_aff / mu) * (mu_aff / mu) : 0.0;
            /* corrector: the second-order term and the centring (not on the padded rows) */
            for (i = 0; i < n; ++i) rc[i] = (lam[i] * t[i] + dlam[i] * dt[i] - sigma * mu) * mask[i];
            direction(qp, s, w, w->rc, 1);
            max_steps(t, dt, lam, dlam, n, &at, &al);
            a = min3(1.0, TAU * at, TAU * al);
        } else {
            a = 1.0;
        }
        {
            int finite = 1;
            for (k = 0; k <= N; ++k) {
                for (j = 0; j < NZ; ++j) {
                    s->z[k][j] += a * w->dz[k][j];
                    s->pi[k][j] += a * w->dpi[k][j];
                    if (!isfinite(s->z[k][j])) finite = 0;
                }
                s->v[k] += a * w->dv[k];
                if (!isfinite(s->v[k])) finite = 0;
            }
            for (i = 0; i < n; ++i) {
                t[i] += a * dt[i];
                lam[i] += a * dlam[i];
            }
            if (!finite) {
                status = PDB_OCP_QP_NUMERICAL;
                break;
            }
        }
    }
    s->iterations = it > max_iter ? max_iter : it;
    s->status = status;
    return status;
}
