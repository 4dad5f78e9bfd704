/* pdb_estimator.c: the angle step's estimate (pdb_estimator.h); the Python reference
 * is python/pendubot/reference/estimator.py, operation for operation. PDB_EST_KIND 3
 * (the MHE, pdb_mhe.c) takes the EKF's paths with its start, update and prediction. */
#include "pdb_estimator.h"

#include <math.h>
#include <string.h>

#include "pdb_data.h"
#include "pdb_model.h"

#if PDB_EST_DELAY < 0 || PDB_EST_DELAY > PDB_EST_DELAY_MAX
#error "PDB_EST_DELAY must be within [0, PDB_EST_DELAY_MAX] samples"
#endif

#define EST_PI 3.14159265358979323846
#define EN PDB_EST_N   /* the EKF's state: 4, or 5 with the disturbance */

#ifndef PDB_EST_STICK
#define PDB_EST_STICK 0   /* 1: the Coulomb friction by velocity stepping (export.est_coulomb_ints) */
#endif
#ifndef PDB_EST_COULOMB
#define PDB_EST_COULOMB 0   /* 1 with PDB_EST_COULOMB_WIDTH (export.est_coulomb_*: when set) */
#endif

/* a in [-pi, pi) as it is (no rounding of a small difference), else wrapped there */
static double wrap_angle(double a)
{
    double w;
    if (a >= -EST_PI && a < EST_PI) return a;
    w = fmod(a + EST_PI, 2.0 * EST_PI);
    if (w < 0) w += 2.0 * EST_PI;
    return w - EST_PI;
}

void pdb_est_reset(pdb_est_t *e)
{
    int i;
    memset(e, 0, sizeof *e);
    for (i = 0; i < EN; ++i) e->P[(EN + 1) * i] = PDB_EST_P0[i];
    for (i = 0; i < 4; ++i) e->x_hat[i] = NAN;
}

static void set_p0(pdb_est_t *e)
{
    int i;
    memset(e->P, 0, sizeof e->P);
    for (i = 0; i < EN; ++i) e->P[(EN + 1) * i] = PDB_EST_P0[i];
    e->d = 0.0;
}

#if PDB_EST_KIND == 3
/* the EKF's (x, d) from the MHE's last node */
static void mhe_sync(pdb_est_t *e)
{
    const double *z = pdb_mhe_z(&e->mhe);
    memcpy(e->x, z, 4 * sizeof z[0]);
#if PDB_EST_N == 5
    e->d = z[4];
#endif
}
#endif

/* q NULL: a missing sample (only the MHE iterates on one) */
static void update(pdb_est_t *e, const double q[2])
{
    double *x = e->x, *P = e->P, K[2 * EN], nu[2];
    int i, j;
#if PDB_EST_KIND == 3
    (void)x, (void)P, (void)K, (void)nu, (void)i, (void)j;
    pdb_mhe_measure(&e->mhe, q);
    mhe_sync(e);
    return;
#endif
    nu[0] = wrap_angle(q[0] - x[0]);
    nu[1] = wrap_angle(q[1] - x[2]);
    if (PDB_EST_KIND == 1) {
        memcpy(K, PDB_KF_L, 8 * sizeof K[0]);
    } else {
        const double s00 = P[0] + PDB_EST_R[0], s01 = P[2];
        const double s10 = P[2 * EN], s11 = P[2 * EN + 2] + PDB_EST_R[1];
        const double det = s00 * s11 - s01 * s10;
        const double inv[2][2] = { { s11 / det, -s01 / det }, { -s10 / det, s00 / det } };
        double HP[2][EN], Pn[EN * EN];
        for (i = 0; i < EN; ++i)
            for (j = 0; j < 2; ++j) K[2 * i + j] = P[EN * i] * inv[0][j] + P[EN * i + 2] * inv[1][j];
        for (j = 0; j < EN; ++j) {
            HP[0][j] = P[j];
            HP[1][j] = P[2 * EN + j];
        }
        for (i = 0; i < EN; ++i)
            for (j = 0; j < EN; ++j)
                Pn[EN * i + j] = P[EN * i + j] - (K[2 * i] * HP[0][j] + K[2 * i + 1] * HP[1][j]);
        for (i = 0; i < EN; ++i)
            for (j = 0; j < EN; ++j) P[EN * i + j] = 0.5 * (Pn[EN * i + j] + Pn[EN * j + i]);
#if PDB_EST_N == 5
        e->d += K[8] * nu[0] + K[9] * nu[1];
#endif
    }
    for (i = 0; i < 4; ++i) x[i] += K[2 * i] * nu[0] + K[2 * i + 1] * nu[1];
    x[0] = q[0] + wrap_angle(x[0] - q[0]);   /* the measurement's branch */
    x[2] = q[1] + wrap_angle(x[2] - q[1]);
}

/* The kf's step of x (in place): the linearized model on the deviation, wrapped angles */
static void kf_step(double x[4], double u)
{
    double d[4], dn[4];
    int i, j;
    d[0] = wrap_angle(x[0] - PDB_Q1_REF);
    d[1] = x[1];
    d[2] = wrap_angle(x[2] - PDB_Q2_REF);
    d[3] = x[3];
    for (i = 0; i < 4; ++i) {
        dn[i] = PDB_KF_BD[i] * u;
        for (j = 0; j < 4; ++j) dn[i] += PDB_KF_AD[4 * i + j] * d[j];
    }
    for (i = 0; i < 4; ++i) x[i] += dn[i] - d[i];
}

void pdb_est_model_step(const double x[4], double u, double xn[4], double F[16], double G[4])
{
    const casadi_real *arg[PDB_EST_PREDICT_SZ_ARG + 1];
    casadi_real *res[PDB_EST_PREDICT_SZ_RES + 1];
    int iw[PDB_EST_PREDICT_SZ_IW + 1];
    /* static, as the QP solver's workspace: one controller per program, and 2.5 KB
     * less on the stack of a small target */
    static casadi_real w[PDB_EST_PREDICT_SZ_W + 1];
    arg[0] = x;
    arg[1] = &u;
    res[0] = xn;
    res[1] = F;
    res[2] = G;
    pdb_est_predict(arg, res, iw, w, 0);
}

/* The EKF's model step from x with torque u (+ e->d with PDB_EST_N = 5, minus the arm's
 * Coulomb friction with PDB_EST_COULOMB): xn, and the Jacobians F = d xn / d x
 * (row-major) and G = d xn / d u */
static void ekf_step(const pdb_est_t *e, const double x[4], double u, double xn[4],
                     double F[16], double G[4])
{
#if PDB_EST_N == 5
    u += e->d;
#endif
#if PDB_EST_COULOMB
    {
#if PDB_EST_STICK
        /* velocity stepping: the friction over the sample is the torque that stops the
         * arm's friction-free rate within it when at most c can (the arm stays stuck: its
         * rate, and what u and d do to it, held at 0), else c against that rate. The
         * smooth sign below cannot be that steep, and its model arm creeps through a stick
         * the rig's arm sits in: the rates and the observer then hunt. The price: in a stuck
         * sample the rate's and d's gains are 0, so a creep the model does not predict is
         * not seen until the torque exceeds c (docs/estimator.md) */
        double f;
        int i, j;
        pdb_est_model_step(x, u, xn, F, G);
        f = G[1] > 0.0 ? xn[1] / G[1] : 0.0;
        if (G[1] > 0.0 && fabs(f) <= e->coulomb) {
            const double F1[4] = {F[4], F[5], F[6], F[7]};
            const double G1 = G[1];
            for (i = 0; i < 4; ++i) {
                xn[i] -= G[i] * f;
                for (j = 0; j < 4; ++j) F[4 * i + j] -= G[i] * F1[j] / G1;
            }
            for (i = 0; i < 4; ++i) G[i] = 0.0;
        } else if (G[1] > 0.0) {   /* (G[1] = d dq1 / d u > 0 on any pendubot's model) */
            f = copysign(e->coulomb, f);
            for (i = 0; i < 4; ++i) xn[i] -= G[i] * f;
        }
#else
        /* the arm's Coulomb friction, held over the sample at the smooth sign of the rate
         * it starts from: a reversal turns it at once, where d alone would take its time
         * constant to follow (the arm hunting about a stick). The sign is never steeper
         * than c PDB_KF_BD[1] (the friction's slope that stops the arm in one sample at
         * x*): held over a sample, a steeper one would turn the model's rate over every
         * sample (an unstable step) */
        const double w = fmax(PDB_EST_COULOMB_WIDTH, PDB_KF_BD[1] * e->coulomb);
        const double t = tanh(x[1] / w);
        const double slope = e->coulomb * (1.0 - t * t) / w;
        int i;
        pdb_est_model_step(x, u - e->coulomb * t, xn, F, G);
        for (i = 0; i < 4; ++i) F[4 * i + 1] -= G[i] * slope;
#endif
    }
#else
    (void)e;
    pdb_est_model_step(x, u, xn, F, G);
#endif
}

/* u(k-j), 1 <= j <= PDB_EST_DELAY_MAX, at step k (after this step's push of u(k-1)) */
static double u_back(const pdb_est_t *e, int j)
{
    return e->u_hist[(e->u_head + PDB_EST_DELAY_MAX - j) % PDB_EST_DELAY_MAX];
}

/* The filter's estimate (at instant k-d+1 once predicted) carried to instant k through
 * u(k-d+1) .. u(k-1): the model's step only, no covariance */
static void ahead(const pdb_est_t *e, double x[4])
{
    int j;
    memcpy(x, e->x, sizeof e->x);
    for (j = PDB_EST_DELAY - 1; j >= 1; --j) {
        if (PDB_EST_KIND == 1) {
            kf_step(x, u_back(e, j));
        } else {
            double xn[4], F[16], G[4];
            ekf_step(e, x, u_back(e, j), xn, F, G);
            memcpy(x, xn, sizeof xn);
        }
    }
}

static void predict(pdb_est_t *e, double u)
{
    int i, j, l;
#if PDB_EST_KIND == 3
    (void)i, (void)j, (void)l;
    pdb_mhe_predict(&e->mhe, u);
    mhe_sync(e);
    return;
#endif
    if (PDB_EST_KIND == 1) {
        kf_step(e->x, u);
    } else {
        double xn[4], F[16], G[4], Fa[EN * EN], FP[EN * EN];
        ekf_step(e, e->x, u, xn, F, G);
        memset(Fa, 0, sizeof Fa);
        for (i = 0; i < 4; ++i)
            for (j = 0; j < 4; ++j) Fa[EN * i + j] = F[4 * i + j];
#if PDB_EST_N == 5
        for (i = 0; i < 4; ++i) Fa[EN * i + 4] = G[i];
        Fa[EN * EN - 1] = 1.0;
#endif
        for (i = 0; i < EN; ++i)
            for (j = 0; j < EN; ++j) {
                FP[EN * i + j] = 0.0;
                for (l = 0; l < EN; ++l) FP[EN * i + j] += Fa[EN * i + l] * e->P[EN * l + j];
            }
        for (i = 0; i < EN; ++i)
            for (j = 0; j < EN; ++j) {
                double s = PDB_EST_Q[EN * i + j];
                for (l = 0; l < EN; ++l) s += FP[EN * i + l] * Fa[EN * j + l];
                e->P[EN * i + j] = s;
            }
        for (i = 0; i < EN; ++i)
            for (j = i + 1; j < EN; ++j) {
                const double s = 0.5 * (e->P[EN * i + j] + e->P[EN * j + i]);
                e->P[EN * i + j] = e->P[EN * j + i] = s;
            }
        memcpy(e->x, xn, sizeof xn);
    }
}

/* The plausibility gate (PDB_EST_GATE): 1 if the pair q is a reading some physical
 * motion explains, 0 if it is a missing sample: non-finite, beyond +-PDB_EST_ANGLE_RANGE
 * or, per angle, farther (wrapped) from the expectation than PDB_EST_GATE_RATE[i] x T +
 * PDB_EST_GATE_MARGIN (one sample of the largest rate: the expectation is carried to
 * this instant). The expectation: the filter's prediction when it holds an estimate,
 * else the last accepted angle moved on at its differenced rate. After more than PDB_EST_GATE_MAX_MISSING missing samples in a
 * row the track is lost: a finite reading in range is taken, and *restart set when it
 * fails the jump test (the estimate starts again from it). */
static int plausible(const pdb_est_t *e, const double q[2], int *restart)
{
    *restart = 0;
    if (!(isfinite(q[0]) && isfinite(q[1]))) return 0;
#if PDB_EST_GATE
    if (!(fabs(q[0]) <= PDB_EST_ANGLE_RANGE && fabs(q[1]) <= PDB_EST_ANGLE_RANGE)) return 0;
    if (e->seen) {
        const double el = (double)(e->gap + 1) * PDB_T;
        int i;
        for (i = 0; i < 2; ++i) {
            const double expect = e->filtering ? e->x[2 * i] : e->q_prev[i] + e->rate[i] * el;
            if (!(fabs(wrap_angle(q[i] - expect)) <= PDB_EST_GATE_RATE[i] * PDB_T + PDB_EST_GATE_MARGIN)) {
                if (e->missing <= PDB_EST_GATE_MAX_MISSING) return 0;
                *restart = 1;
                return 1;
            }
        }
    }
#else
    (void)e;
#endif
    return 1;
}

void pdb_est_measure(pdb_est_t *e, const double q[2], double u_prev, double x_hat[4])
{
    int restart, bridged, i;
    int finite;
    e->u_hist[e->u_head] = u_prev;
    e->u_head = (e->u_head + 1) % PDB_EST_DELAY_MAX;
    finite = plausible(e, q, &restart);   /* the pair is used */
    if (restart) {   /* as after a reset: angles as measured, rates 0, the filter from them */
        e->seen = 0;
        e->rate[0] = e->rate[1] = 0.0;
        e->filtering = 0;
    }
    if (finite) {
        if (e->seen)
            for (i = 0; i < 2; ++i)
                e->rate[i] = wrap_angle(q[i] - e->q_prev[i]) / ((double)(e->gap + 1) * PDB_T);
        e->seen = 1;
        e->q_prev[0] = q[0];
        e->q_prev[1] = q[1];
        e->gap = 0;
        e->missing = 0;
    } else {
        if (e->seen && e->gap < 1000000) ++e->gap;
        if (e->missing < 1000000) ++e->missing;
    }
    /* a missing sample the gate bridges: the estimate predicted through it */
    bridged = !finite && PDB_EST_GATE && e->seen && e->missing <= PDB_EST_GATE_MAX_MISSING;
    for (i = 0; i < 2; ++i) {
        e->xd[2 * i] = finite ? q[i]
                     : bridged ? e->q_prev[i] + e->rate[i] * ((double)e->gap * PDB_T) : NAN;
        e->xd[2 * i + 1] = e->rate[i];
    }
    if (PDB_EST_KIND == 2 || PDB_EST_KIND == 3) {
        if (finite) {
            if (e->filtering) {
                update(e, q);
            } else {
                memcpy(e->x, e->xd, sizeof e->x);
                set_p0(e);
                e->filtering = 1;
#if PDB_EST_KIND == 3
                {
                    double z[EN];
                    memcpy(z, e->xd, sizeof e->xd);
#if PDB_EST_N == 5
                    z[4] = 0.0;
#endif
                    pdb_mhe_start(&e->mhe, z, PDB_EST_P0);
                }
#endif
            }
        } else if (PDB_EST_KIND == 3 && e->filtering) {
            update(e, NULL);
        }
        if (e->filtering && PDB_EST_DELAY >= 1) predict(e, u_back(e, PDB_EST_DELAY));
        if (e->filtering) ahead(e, x_hat);
        else memcpy(x_hat, e->x, sizeof e->x);
    } else if (PDB_EST_KIND == 1 && e->filtering) {
        if (finite) update(e, q);
        if (PDB_EST_DELAY >= 1) predict(e, u_back(e, PDB_EST_DELAY));
        ahead(e, x_hat);
    } else {
        memcpy(x_hat, e->xd, sizeof e->xd);
    }
    if (!finite && !bridged)
        for (i = 0; i < 4; ++i) x_hat[i] = NAN;
    memcpy(e->x_hat, x_hat, sizeof e->x_hat);
}

void pdb_est_after_step(pdb_est_t *e, double u, int mode, double u_prev)
{
    (void)u_prev;   /* u(k-1): in the ring since pdb_est_measure */
    if (PDB_EST_KIND == 2 || PDB_EST_KIND == 3) {
        if (e->filtering && PDB_EST_DELAY == 0) predict(e, u);
    } else if (PDB_EST_KIND == 1) {
        if (mode != 1) {
            e->filtering = 0;
        } else if (!e->filtering) {
            if (isfinite(e->xd[0]) && isfinite(e->xd[2])) {
                memcpy(e->x, e->xd, sizeof e->x);
                e->filtering = 1;
                predict(e, PDB_EST_DELAY >= 1 ? u_back(e, PDB_EST_DELAY) : u);
            }
        } else if (PDB_EST_DELAY == 0) {
            predict(e, u);
        }
    }
}

size_t pdb_est_size(void)
{
    return sizeof(pdb_est_t);
}

int pdb_est_kind(void)
{
    return PDB_EST_KIND;
}
