/* pdb_mhe.c: the moving-horizon estimator (pdb_mhe.h); the Python reference is
 * python/pendubot/reference/mhe.py, operation for operation. */
#include "pdb_mhe.h"
#include "pdb_estimator.h"   /* pdb_est_model_step */

#if PDB_EST_KIND == 3

#include <math.h>
#include <string.h>

#include "pdb_model.h"

#define N PDB_EST_N
#define NN (PDB_EST_N * PDB_EST_N)
#define MHE_PI 3.14159265358979323846

static double wrap_angle(double a)   /* pdb_estimator.c's */
{
    double w;
    if (a >= -MHE_PI && a < MHE_PI) return a;
    w = fmod(a + MHE_PI, 2.0 * MHE_PI);
    if (w < 0) w += 2.0 * MHE_PI;
    return w - MHE_PI;
}

/* The model step (z, u) -> (zn, A = d zn / d z, row-major): pdb_est_predict with u + d
 * (N = 5, d a random walk) */
static void model_step(const double z[N], double u, double zn[N], double A[NN])
{
    double F[16], G[4], ud = u;
    int i, j;
#if PDB_EST_N == 5
    ud = u + z[4];
#endif
    pdb_est_model_step(z, ud, zn, F, G);
    memset(A, 0, NN * sizeof A[0]);
    for (i = 0; i < 4; ++i)
        for (j = 0; j < 4; ++j) A[N * i + j] = F[4 * i + j];
#if PDB_EST_N == 5
    for (i = 0; i < 4; ++i) A[N * i + 4] = G[i];
    A[NN - 1] = 1.0;
    zn[4] = z[4];
#else
    (void)G;
#endif
}

/* q: the process noise variances, the rates' entries inflated where |w| exceeds
 * PDB_EST_MHE_HUBER stds (mhe.py's huber_variances) */
static void huber_variances(const double w[N], double q[N])
{
    int i;
    for (i = 0; i < N; ++i) q[i] = PDB_EST_Q[(N + 1) * i];
#if PDB_EST_MHE_HUBER_ON
    for (i = 1; i <= 3; i += 2)
        if (q[i] > 0) {
            const double s = fabs(w[i]) / (PDB_EST_MHE_HUBER * sqrt(q[i]));
            if (s > 1.0) q[i] *= s;
        }
#else
    (void)w;
#endif
}

/* The Kalman update of (m, S) with the angles' residual e (mhe.py's _update) */
static void kalman_update(double m[N], double S[NN], const double e[2])
{
    const double s00 = S[0] + PDB_EST_R[0], s01 = S[2];
    const double s10 = S[2 * N], s11 = S[2 * N + 2] + PDB_EST_R[1];
    const double det = s00 * s11 - s01 * s10;
    const double inv[2][2] = { { s11 / det, -s01 / det }, { -s10 / det, s00 / det } };
    double K[N][2], Sn[NN], nu[2];
    int i, j;
    for (i = 0; i < N; ++i)
        for (j = 0; j < 2; ++j) K[i][j] = S[N * i] * inv[0][j] + S[N * i + 2] * inv[1][j];
    nu[0] = e[0] - m[0];
    nu[1] = e[1] - m[2];
    for (i = 0; i < N; ++i) m[i] = m[i] + (K[i][0] * nu[0] + K[i][1] * nu[1]);
    for (i = 0; i < N; ++i)
        for (j = 0; j < N; ++j) Sn[N * i + j] = S[N * i + j] - (K[i][0] * S[j] + K[i][1] * S[2 * N + j]);
    for (i = 0; i < N; ++i)
        for (j = 0; j < N; ++j) S[N * i + j] = 0.5 * (Sn[N * i + j] + Sn[N * j + i]);
}

/* S <- A S A' + diag(q), symmetrized */
static void propagate(const double A[NN], double S[NN], const double q[N])
{
    double AS[NN], T[NN];
    int i, j, l;
    for (i = 0; i < N; ++i)
        for (j = 0; j < N; ++j) {
            double s = 0.0;
            for (l = 0; l < N; ++l) s += A[N * i + l] * S[N * l + j];
            AS[N * i + j] = s;
        }
    for (i = 0; i < N; ++i)
        for (j = 0; j < N; ++j) {
            double s = 0.0;
            for (l = 0; l < N; ++l) s += AS[N * i + l] * A[N * j + l];
            T[N * i + j] = s + (i == j ? q[i] : 0.0);
        }
    for (i = 0; i < N; ++i)
        for (j = 0; j < N; ++j) S[N * i + j] = 0.5 * (T[N * i + j] + T[N * j + i]);
}

/* B <- S^-1 B (N x N) for S symmetric positive definite, by its Cholesky factor;
 * 0 when S is not positive definite */
static int chol_solve(const double S[NN], double B[NN])
{
    double L[NN];
    int i, j, k, c;
    memset(L, 0, sizeof L);
    for (j = 0; j < N; ++j) {
        double s = S[N * j + j];
        for (k = 0; k < j; ++k) s -= L[N * j + k] * L[N * j + k];
        if (!(s > 0.0)) return 0;
        L[N * j + j] = sqrt(s);
        for (i = j + 1; i < N; ++i) {
            double t = S[N * i + j];
            for (k = 0; k < j; ++k) t -= L[N * i + k] * L[N * j + k];
            L[N * i + j] = t / L[N * j + j];
        }
    }
    for (c = 0; c < N; ++c) {
        for (i = 0; i < N; ++i) {          /* L y = b */
            double s = B[N * i + c];
            for (k = 0; k < i; ++k) s -= L[N * i + k] * B[N * k + c];
            B[N * i + c] = s / L[N * i + i];
        }
        for (i = N - 1; i >= 0; --i) {     /* L' x = y */
            double s = B[N * i + c];
            for (k = i + 1; k < N; ++k) s -= L[N * k + i] * B[N * k + c];
            B[N * i + c] = s / L[N * i + i];
        }
    }
    return 1;
}

/* the recursion's scratch (static: one estimator a program) */
static struct {
    double a[PDB_EST_MHE_M * N], A[PDB_EST_MHE_M * NN], q[PDB_EST_MHE_M * N];
    double mf[PDB_MHE_NODES * N], Sf[PDB_MHE_NODES * NN];
    double mp[PDB_MHE_NODES * N], Sp[PDB_MHE_NODES * NN];
    double dz[PDB_MHE_NODES * N];
} ws;

/* One Gauss-Newton iteration of the window (mhe.py's iterate: evaluate, the Huber
 * variances, gn_step); the nodes move only when the step is finite */
static pdb_mhe_status_t iterate(pdb_mhe_t *mh)
{
    const int L = mh->len;
    double m[N], S[NN];
    int i, j, k;
    for (j = 0; j < L; ++j) {
        double zn[N], w[N];
        model_step(&mh->X[N * j], mh->U[j], zn, &ws.A[NN * j]);
        for (i = 0; i < N; ++i) {
            ws.a[N * j + i] = zn[i] - mh->X[N * (j + 1) + i];
            w[i] = -ws.a[N * j + i];
        }
        huber_variances(w, &ws.q[N * j]);
    }
    for (i = 0; i < N; ++i) m[i] = mh->zbar[i] - mh->X[i];
    memcpy(S, mh->P, sizeof S);
    for (j = 0; j <= L; ++j) {
        if (mh->has_y[j]) {
            double e[2];
            e[0] = wrap_angle(mh->Y[2 * j] - mh->X[N * j]);
            e[1] = wrap_angle(mh->Y[2 * j + 1] - mh->X[N * j + 2]);
            kalman_update(m, S, e);
        }
        memcpy(&ws.mf[N * j], m, sizeof m);
        memcpy(&ws.Sf[NN * j], S, sizeof S);
        if (j < L) {
            const double *A = &ws.A[NN * j];
            double mn[N];
            for (i = 0; i < N; ++i) {
                double s = 0.0;
                for (k = 0; k < N; ++k) s += A[N * i + k] * m[k];
                mn[i] = s + ws.a[N * j + i];
            }
            memcpy(m, mn, sizeof m);
            propagate(A, S, &ws.q[N * j]);
            memcpy(&ws.mp[N * (j + 1)], m, sizeof m);
            memcpy(&ws.Sp[NN * (j + 1)], S, sizeof S);
        }
    }
    memcpy(&ws.dz[N * L], &ws.mf[N * L], N * sizeof(double));
    for (j = L - 1; j >= 0; --j) {
        const double *A = &ws.A[NN * j], *Sf = &ws.Sf[NN * j];
        double Gt[NN], r[N];
        for (i = 0; i < N; ++i)           /* A Sf */
            for (k = 0; k < N; ++k) {
                double s = 0.0;
                int l;
                for (l = 0; l < N; ++l) s += A[N * i + l] * Sf[N * l + k];
                Gt[N * i + k] = s;
            }
        if (!chol_solve(&ws.Sp[NN * (j + 1)], Gt)) return PDB_MHE_ERR_NOT_PD;
        for (i = 0; i < N; ++i) r[i] = ws.dz[N * (j + 1) + i] - ws.mp[N * (j + 1) + i];
        for (i = 0; i < N; ++i) {
            double s = 0.0;
            for (k = 0; k < N; ++k) s += Gt[N * k + i] * r[k];
            ws.dz[N * j + i] = ws.mf[N * j + i] + s;
        }
    }
    for (i = 0; i < N * (L + 1); ++i)
        if (!isfinite(ws.dz[i])) return PDB_MHE_ERR_NONFINITE;
    for (i = 0; i < N * (L + 1); ++i) mh->X[i] = mh->X[i] + ws.dz[i];
    return PDB_MHE_OK;
}

void pdb_mhe_start(pdb_mhe_t *mh, const double z[N], const double p0_diag[N])
{
    int i;
    memset(mh, 0, sizeof *mh);
    memcpy(mh->X, z, N * sizeof z[0]);
    memcpy(mh->zbar, z, N * sizeof z[0]);
    for (i = 0; i < N; ++i) mh->P[(N + 1) * i] = p0_diag[i];
}

pdb_mhe_status_t pdb_mhe_measure(pdb_mhe_t *mh, const double *y)
{
    const int L = mh->len;
    int it, i;
    pdb_mhe_status_t st = PDB_MHE_OK;
    mh->has_y[L] = y != NULL;
    if (y) {
        mh->Y[2 * L] = y[0];
        mh->Y[2 * L + 1] = y[1];
    }
    for (it = 0; it < PDB_EST_MHE_ITER; ++it) {
        pdb_mhe_status_t s = iterate(mh);
        if (s != PDB_MHE_OK) st = s;
    }
    if (y)
        for (i = 0; i < 2; ++i) {
            const int k = 2 * i;
            if (fabs(mh->X[N * L + k] - y[i]) >= MHE_PI) {
                const double s = 2.0 * MHE_PI * floor((y[i] - mh->X[N * L + k]) / (2.0 * MHE_PI) + 0.5);
                int j;
                for (j = 0; j <= L; ++j) mh->X[N * j + k] += s;
                mh->zbar[k] += s;
            }
        }
    mh->status = st;
    return st;
}

pdb_mhe_status_t pdb_mhe_predict(pdb_mhe_t *mh, double u)
{
    double zn[N], A[NN];
    int L = mh->len;
    model_step(&mh->X[N * L], u, zn, A);
    for (;;) {
        if (L < PDB_EST_MHE_M) {
            memcpy(&mh->X[N * (L + 1)], zn, sizeof zn);
            mh->U[L] = u;
            mh->has_y[L + 1] = 0;
            mh->len = L + 1;
            return PDB_MHE_OK;
        } else {  /* the window is full: z_0 leaves into the arrival cost (mhe.py's arrival_update) */
            double zn0[N], A0[NN], w[N], q0[N], m[N], S[NN], d[N], mn[N];
            int i, k;
            model_step(mh->X, mh->U[0], zn0, A0);
            for (i = 0; i < N; ++i) w[i] = mh->X[N + i] - zn0[i];
            huber_variances(w, q0);
            memcpy(m, mh->zbar, sizeof m);
            memcpy(S, mh->P, sizeof S);
            if (mh->has_y[0]) {
                double e[2];
                e[0] = m[0] + wrap_angle(mh->Y[0] - m[0]);
                e[1] = m[2] + wrap_angle(mh->Y[1] - m[2]);
                kalman_update(m, S, e);
            }
            for (i = 0; i < N; ++i) d[i] = m[i] - mh->X[i];
            for (i = 0; i < N; ++i) {
                double s = 0.0;
                for (k = 0; k < N; ++k) s += A0[N * i + k] * d[k];
                mn[i] = zn0[i] + s;
            }
            propagate(A0, S, q0);
            memcpy(mh->zbar, mn, sizeof mn);
            memcpy(mh->P, S, sizeof S);
            /* the window moves on: append first (as mhe.py does), then drop node 0 */
            memmove(mh->X, &mh->X[N], (size_t)(N * L) * sizeof mh->X[0]);
            memmove(mh->U, &mh->U[1], (size_t)(L - 1) * sizeof mh->U[0]);
            memmove(mh->Y, &mh->Y[2], (size_t)(2 * L) * sizeof mh->Y[0]);
            memmove(mh->has_y, &mh->has_y[1], (size_t)L * sizeof mh->has_y[0]);
            L = L - 1;
        }
    }
}

const double *pdb_mhe_z(const pdb_mhe_t *mh)
{
    return &mh->X[N * mh->len];
}

#else
typedef int pdb_mhe_unused;   /* ISO C forbids an empty translation unit */
#endif /* PDB_EST_KIND == 3 */
