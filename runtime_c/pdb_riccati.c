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

#include <math.h>
#include <string.h>

#define NZ PDB_QP_NZ
#define TAU 0.995

size_t pdb_qp_size(void) { return sizeof(pdb_qp_t); }
size_t pdb_qp_sol_size(void) { return sizeof(pdb_qp_sol_t); }
size_t pdb_qp_work_size(void) { return sizeof(pdb_qp_work_t); }

static double dot5(const double *a, const double *b)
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

/* y = M' x */
static void mtv(const double *M, const double *x, double *y)
{
    int i, j;
    for (i = 0; i < NZ; ++i) y[i] = 0.0;
    for (j = 0; j < NZ; ++j) {
        const double xj = x[j];
        for (i = 0; i < NZ; ++i) y[i] += M[j * NZ + i] * xj;
    }
}

/* The KKT residuals at (z, v, pi, lam, t); returns the largest |entry|, *mu the mean
 * complementarity. */
static double residuals(const pdb_qp_t *qp, const pdb_qp_sol_t *s, pdb_qp_work_t *w,
                        int mtot, double *mu)
{
    const int N = qp->N;
    double res = 0.0, comp = 0.0;
    int k, i, j;
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        const double *z = s->z[k];
        const double vk = (k < N) ? s->v[k] : 0.0;
        double tmp[NZ];
        /* rows */
        for (i = 0; i < m; ++i) {
            const double Gw = dot5(qp->Gz[k] + i * NZ, z) + ((k < N) ? qp->Gv[k][i] * vk : 0.0);
            const double ri = Gw + s->t[k][i] - qp->h[k][i];
            w->ri[k][i] = ri;
            if (fabs(ri) > res) res = fabs(ri);
            comp += s->lam[k][i] * s->t[k][i];
        }
        /* r_v */
        if (k < N) {
            double rv = qp->R[k] * vk + dot5(qp->S[k], z) + qp->r[k];
            for (i = 0; i < m; ++i) rv += qp->Gv[k][i] * s->lam[k][i];
            rv += dot5(qp->B[k], s->pi[k + 1]);
            w->rv[k] = rv;
            if (fabs(rv) > res) res = fabs(rv);
        } else {
            w->rv[k] = 0.0;
        }
        /* r_z (z_0 given: 0) */
        if (k == 0) {
            for (j = 0; j < NZ; ++j) w->rz[0][j] = 0.0;
        } else {
            mv(qp->Q[k], z, w->rz[k]);
            for (j = 0; j < NZ; ++j) {
                w->rz[k][j] += qp->q[k][j] - s->pi[k][j];
                if (k < N) w->rz[k][j] += qp->S[k][j] * vk;
            }
            for (i = 0; i < m; ++i)
                for (j = 0; j < NZ; ++j) w->rz[k][j] += qp->Gz[k][i * NZ + j] * s->lam[k][i];
            if (k < N) {
                mtv(qp->A[k], s->pi[k + 1], tmp);
                for (j = 0; j < NZ; ++j) w->rz[k][j] += tmp[j];
            }
            for (j = 0; j < NZ; ++j)
                if (fabs(w->rz[k][j]) > res) res = fabs(w->rz[k][j]);
        }
        /* r_e: the row defining z_k */
        if (k == 0) {
            for (j = 0; j < NZ; ++j) w->re[0][j] = 0.0;
        } else {
            mv(qp->A[k - 1], s->z[k - 1], tmp);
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

/* The backward recursion's matrices for the weights W = lam / t. 0 on success, -1 when a
 * pivot Re is not positive. */
static int factor(const pdb_qp_t *qp, pdb_qp_work_t *w)
{
    const int N = qp->N;
    double Qt[NZ * NZ], PA[NZ * NZ], PB[NZ];
    int k, i, j, l;
    /* P_N = Qt_N */
    {
        const int m = qp->m[N];
        memcpy(w->P[N], qp->Q[N], sizeof Qt);
        for (l = 0; l < m; ++l) {
            const double *g = qp->Gz[N] + l * NZ;
            const double W = w->W[N][l];
            for (i = 0; i < NZ; ++i)
                for (j = 0; j < NZ; ++j) w->P[N][i * NZ + j] += g[i] * W * g[j];
        }
    }
    for (k = N - 1; k >= 0; --k) {
        const int m = qp->m[k];
        const double *A = qp->A[k], *B = qp->B[k], *Pn = w->P[k + 1];
        double St[NZ], Rt = qp->R[k], Re, Ri;
        memcpy(St, qp->S[k], sizeof St);
        if (k > 0) memcpy(Qt, qp->Q[k], sizeof Qt);
        for (l = 0; l < m; ++l) {
            const double *g = qp->Gz[k] + l * NZ;
            const double gv = qp->Gv[k][l];
            const double W = w->W[k][l];
            for (i = 0; i < NZ; ++i) St[i] += gv * W * g[i];
            Rt += gv * W * gv;
            if (k > 0)
                for (i = 0; i < NZ; ++i)
                    for (j = 0; j < NZ; ++j) Qt[i * NZ + j] += g[i] * W * g[j];
        }
        /* PA = P A, PB = P B */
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
        Re = Rt + dot5(B, PB);
        if (!(Re > 0.0)) return -1;
        Ri = 1.0 / Re;
        for (j = 0; j < NZ; ++j) {
            double s = St[j];
            for (l = 0; l < NZ; ++l) s += B[l] * PA[l * NZ + j];
            w->Se[k][j] = s;
            w->K[k][j] = -Ri * s;
        }
        w->Ri[k] = Ri;
        if (k > 0) {
            double *P = w->P[k];
            for (i = 0; i < NZ; ++i)
                for (j = 0; j < NZ; ++j) {
                    double s = Qt[i * NZ + j];
                    for (l = 0; l < NZ; ++l) s += A[l * NZ + i] * PA[l * NZ + j];
                    P[i * NZ + j] = s + w->Se[k][i] * w->K[k][j];
                }
            for (i = 0; i < NZ; ++i)
                for (j = i + 1; j < NZ; ++j) {
                    const double a = 0.5 * (P[i * NZ + j] + P[j * NZ + i]);
                    P[i * NZ + j] = a;
                    P[j * NZ + i] = a;
                }
        }
    }
    return 0;
}

/* The Newton direction for the complementarity residual rc. */
static void direction(const pdb_qp_t *qp, const pdb_qp_sol_t *s, pdb_qp_work_t *w,
                      double rc[][PDB_QP_MMAX])
{
    const int N = qp->N;
    double Pb[NZ], tmp[NZ];
    int k, i, j;
    /* g, and the linear terms qt (k >= 1), rt (k < N) */
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        for (i = 0; i < m; ++i)
            w->g[k][i] = (s->lam[k][i] * w->ri[k][i] - rc[k][i]) / s->t[k][i];
        if (k > 0) {
            for (j = 0; j < NZ; ++j) w->qt[k][j] = w->rz[k][j];
            for (i = 0; i < m; ++i)
                for (j = 0; j < NZ; ++j) w->qt[k][j] += qp->Gz[k][i * NZ + j] * w->g[k][i];
        }
        if (k < N) {
            double rt = w->rv[k];
            for (i = 0; i < m; ++i) rt += qp->Gv[k][i] * w->g[k][i];
            w->rt[k] = rt;
        }
    }
    /* backward */
    memcpy(w->p[N], w->qt[N], sizeof Pb);
    for (k = N - 1; k >= 0; --k) {
        double kk;
        mv(w->P[k + 1], w->re[k + 1], Pb);
        for (j = 0; j < NZ; ++j) Pb[j] += w->p[k + 1][j];
        kk = -w->Ri[k] * (w->rt[k] + dot5(qp->B[k], Pb));
        w->kff[k] = kk;
        if (k > 0) {
            mtv(qp->A[k], Pb, tmp);
            for (j = 0; j < NZ; ++j) w->p[k][j] = w->qt[k][j] + tmp[j] + w->Se[k][j] * kk;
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
        mv(qp->A[k], w->dz[k], tmp);
        for (j = 0; j < NZ; ++j) w->dz[k + 1][j] = tmp[j] + qp->B[k][j] * dv + w->re[k + 1][j];
    }
    w->dv[N] = 0.0;
    for (k = 1; k <= N; ++k) {
        mv(w->P[k], w->dz[k], tmp);
        for (j = 0; j < NZ; ++j) w->dpi[k][j] = tmp[j] + w->p[k][j];
    }
    /* dlam, dt */
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        for (i = 0; i < m; ++i) {
            const double Gdw = dot5(qp->Gz[k] + i * NZ, w->dz[k]) +
                               ((k < N) ? qp->Gv[k][i] * w->dv[k] : 0.0);
            w->dlam[k][i] = w->W[k][i] * Gdw + w->g[k][i];
            w->dt[k][i] = -w->ri[k][i] - Gdw;
        }
    }
}

/* The largest a with x + a dx >= 0 over the rows (HUGE_VAL: any). */
static double max_step(const pdb_qp_t *qp, double x[][PDB_QP_MMAX], double dx[][PDB_QP_MMAX])
{
    double a = HUGE_VAL;
    int k, i;
    for (k = 0; k <= qp->N; ++k)
        for (i = 0; i < qp->m[k]; ++i)
            if (dx[k][i] < 0.0) {
                const double c = -x[k][i] / dx[k][i];
                if (c < a) a = c;
            }
    return a;
}

static double min3(double a, double b, double c)
{
    double r = a < b ? a : b;
    return r < c ? r : c;
}

static int bad_data(const pdb_qp_t *qp, const double *z0)
{
    int k, i, j;
    double acc = 0.0;
    if (qp->N < 1 || qp->N > PDB_QP_NMAX) return 1;
    for (k = 0; k <= qp->N; ++k)
        if (qp->m[k] < 0 || qp->m[k] > PDB_QP_MMAX) return 1;
    /* one sum of everything: finite iff every entry is (a NaN or inf propagates) */
    for (j = 0; j < NZ; ++j) acc += 0.0 * z0[j];
    for (k = 0; k <= qp->N; ++k) {
        for (j = 0; j < NZ * NZ; ++j) acc += 0.0 * qp->Q[k][j];
        for (j = 0; j < NZ; ++j) acc += 0.0 * qp->q[k][j];
        for (i = 0; i < qp->m[k]; ++i) {
            acc += 0.0 * qp->h[k][i] + (k < qp->N ? 0.0 * qp->Gv[k][i] : 0.0);
            for (j = 0; j < NZ; ++j) acc += 0.0 * qp->Gz[k][i * NZ + j];
        }
        if (k < qp->N) {
            acc += 0.0 * (qp->R[k] + qp->r[k]);
            for (j = 0; j < NZ * NZ; ++j) acc += 0.0 * qp->A[k][j];
            for (j = 0; j < NZ; ++j) acc += 0.0 * (qp->S[k][j] + qp->B[k][j] + qp->b[k][j]);
        }
    }
    return !(acc == 0.0);
}

pdb_qp_status_t pdb_qp_solve(const pdb_qp_t *qp, const double z0[PDB_QP_NZ], double tol,
                             double res_tol, int max_iter, pdb_qp_work_t *w,
                             pdb_qp_sol_t *s)
{
    int N, k, i, j, it, mtot = 0, status = PDB_QP_MAXITER;
    double mu0 = 1.0;
    if (s == NULL) return PDB_QP_BADARG;
    memset(s, 0, sizeof *s);
    if (qp == NULL || z0 == NULL || w == NULL || max_iter < 0 || bad_data(qp, z0)) {
        s->status = PDB_QP_BADARG;
        return PDB_QP_BADARG;
    }
    N = qp->N;
    /* cold start */
    for (j = 0; j < NZ; ++j) s->z[0][j] = z0[j];
    for (k = 0; k <= N; ++k) {
        const int m = qp->m[k];
        mtot += m;
        for (i = 0; i < m; ++i) {
            const double slack = qp->h[k][i] - dot5(qp->Gz[k] + i * NZ, s->z[k]);
            s->t[k][i] = slack > 1.0 ? slack : 1.0;
            s->lam[k][i] = 1.0;
        }
    }
    for (it = 0; it <= max_iter; ++it) {
        double mu, res, a;
        res = residuals(qp, s, w, mtot, &mu);
        if (it == 0) mu0 = mu > 1.0 ? mu : 1.0;
        if (res <= res_tol && mu <= tol) {
            status = PDB_QP_SOLVED;
            break;
        }
        if (mu > 1e12 * mu0) {
            status = PDB_QP_DIVERGED;
            break;
        }
        if (it == max_iter) break;
        for (k = 0; k <= N; ++k)
            for (i = 0; i < qp->m[k]; ++i) w->W[k][i] = s->lam[k][i] / s->t[k][i];
        if (factor(qp, w) != 0) {
            status = PDB_QP_NUMERICAL;
            break;
        }
        /* predictor: rc = lam t */
        {
            double (*rc)[PDB_QP_MMAX] = w->rc;
            for (k = 0; k <= N; ++k)
                for (i = 0; i < qp->m[k]; ++i) rc[k][i] = s->lam[k][i] * s->t[k][i];
            direction(qp, s, w, rc);
            if (mtot > 0) {
                double a_aff, mu_aff = 0.0, sigma;
                a_aff = min3(1.0, max_step(qp, s->t, w->dt), max_step(qp, s->lam, w->dlam));
                for (k = 0; k <= N; ++k)
                    for (i = 0; i < qp->m[k]; ++i)
                        mu_aff += (s->lam[k][i] + a_aff * w->dlam[k][i]) *
                                  (s->t[k][i] + a_aff * w->dt[k][i]);
                mu_aff /= (double)mtot;
                sigma = (mu > 0.0) ? (mu_aff / mu) * (mu_aff / mu) * (mu_aff / mu) : 0.0;
                for (k = 0; k <= N; ++k)
                    for (i = 0; i < qp->m[k]; ++i)
                        rc[k][i] = s->lam[k][i] * s->t[k][i] + w->dlam[k][i] * w->dt[k][i] -
                                   sigma * mu;
                direction(qp, s, w, rc);
                a = min3(1.0, TAU * max_step(qp, s->t, w->dt), TAU * max_step(qp, s->lam, w->dlam));
            } else {
                a = 1.0;
            }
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
                for (i = 0; i < qp->m[k]; ++i) {
                    s->t[k][i] += a * w->dt[k][i];
                    s->lam[k][i] += a * w->dlam[k][i];
                }
            }
            if (!finite) {
                status = PDB_QP_NUMERICAL;
                break;
            }
        }
    }
    s->iterations = it > max_iter ? max_iter : it;
    s->status = status;
    return (pdb_qp_status_t)status;
}
