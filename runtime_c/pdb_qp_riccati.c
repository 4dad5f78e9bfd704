/*
 * pdb_qp_riccati.c: the QP by a Mehrotra primal-dual interior-point method on its stage
 * form, each Newton system solved by a Riccati recursion over the N stages (O(N) an
 * iteration), finished by an active-set polish that makes the solution exact
 * (docs/qp_riccati.md; the same iterations as python/pendubot/reference/qp_riccati.py).
 *
 * Stage form (codegen/pendubot_codegen/qp_stages.py, generated PDB_RIC_* data):
 *     z_0 = 0, z_{k+1} = A z_k + B f_k,   row j at stage k:  G_j z_k + D_j f_k in [l, u]
 * where A's last column is zero (z = (xi, w), w = the f-part of the last torque). Rows are
 * kept in stage order (PDB_RIC_START, the condensed index PDB_RIC_ROW).
 *
 * Per row two slacks and multipliers: t_hi = u - r, t_lo = r - l (r = G z + D f).
 *   W = lam_hi / t_hi + lam_lo / t_lo; y = lam_hi - lam_lo;
 *   grad_k = 2 s f_k + D'y_k + B'c_{k+1},  c_k = G_k'y_k + A'c_{k+1}  (the condensed A'y)
 *   Newton: min sum 1/2 Rt df^2 + df S dz + 1/2 dz'Q dz + linear terms, by Riccati; the
 *   dual residual 2 s f + A'y is zero from the cold start on (a step scales it by 1 - alpha)
 *   and the rows r are carried along the steps.
 * Polish: the active sides (lam > t) as equalities, the method of multipliers with weight
 * RHO on one factorization, until the active rows hold to EQ_TOL and the Lagrangian's
 * gradient is below STAT_TOL; accepted when it converged, every row holds to FEAS_TOL and
 * every multiplier has its side's sign. Cold start every solve: reset and shift do nothing.
 * The stages k < N (two rows each, the same at every stage) run CasADi's kernels pdb_ric_*
 * (generated pdb_ric.c, the constants folded in); stage N's rows run the loops here.
 *
 * Work: at most max_iter iterations, each failed polish counted as PDB_RIC_POLISH_COST of
 * them, and one polish more: bounded whatever the number of polishes.
 * Status: SOLVED (a polished, checked solution), MAXITER (the cap was reached), INFEASIBLE
 * (a Farkas certificate), FAILED (the IPM converged but no polish passed its checks, or a
 * Riccati pivot was not positive), NONFINITE (a non-finite iterate).
 * C99, static workspace, no malloc, no printf.
 */
#include "pdb_qp.h"

#include <math.h>
#include <string.h>

#include "pdb_ric.h"

#define NZ PDB_RIC_NZ
#define NS PDB_N            /* stages with an input: 0..NS-1; stage NS has rows only */
#define M PDB_N_ROWS

static double f[NS], df[NS];
static double lo_s[M], hi_s[M];                 /* bounds in stage order */
static double t_hi[M], t_lo[M], l_hi[M], l_lo[M];
static double rp_hi[M], rp_lo[M], r_row[M], w_row[M], g_row[M];
static double dr[M], dt_hi[M], dt_lo[M], dl_hi[M], dl_lo[M];
static double z[NS + 1][NZ], dz[NS + 1][NZ];
static double zero_ns[NS];
static double Kg[NS][NZ], Re[NS];               /* the factorization: K_k, Re_k */
static double pgrad[NS];
static int act[M];                              /* polish: +1 upper, -1 lower, 0 inactive */
static double yp[M], bact[M];
static int max_iter = PDB_QP_MAX_ITER;

void pdb_qp_reset(void) {}

void pdb_qp_shift(void) {}

int pdb_qp_set_max_iter(int n)
{
    if (n < 1) {
        return -1;
    }
    max_iter = n;
    return 0;
}

const char *pdb_qp_backend(void)
{
    return "riccati";
}

/* The stage kernels of pdb_ric.c (CasADi, the stage form's constants folded in) for the
 * stages k < N, each of which has the same two rows; stage N's rows by the loops here. */
#define NP (NZ * (NZ + 1) / 2)   /* P packed: its upper triangle row by row */
static double wk[PDB_RIC_FACTOR_SZ_W + PDB_RIC_BACK_SZ_W + PDB_RIC_FWD_SZ_W + PDB_RIC_ADJ_SZ_W];
static casadi_int iwk[1];

/* rows of stage N: r = G z */
static void rows_N(const double *zN, double *r)
{
    int a, j;
    for (a = PDB_RIC_START[NS]; a < PDB_RIC_START[NS + 1]; ++a) {
        double s = 0.0;
        for (j = 0; j < NZ; ++j) s += PDB_RIC_G[a * NZ + j] * zN[j];
        r[a] = s;
    }
}

/* y = G_N' v (stage N's rows) */
static void rows_N_t(const double *v, double *y)
{
    int a, j;
    for (j = 0; j < NZ; ++j) y[j] = 0.0;
    for (a = PDB_RIC_START[NS]; a < PDB_RIC_START[NS + 1]; ++a) {
        for (j = 0; j < NZ; ++j) y[j] += PDB_RIC_G[a * NZ + j] * v[a];
    }
}

/* z = states of f (z_0 = 0), r = the rows */
static void simulate(const double *fv, double zz[][NZ], double *r)
{
    const double *arg[2];
    double *res[2];
    int k, i;
    for (i = 0; i < NZ; ++i) zz[0][i] = 0.0;
    for (k = 0; k < NS; ++k) {
        arg[0] = zz[k];
        arg[1] = fv + k;
        res[0] = zz[k + 1];
        res[1] = r + PDB_RIC_START[k];
        (void)pdb_ric_fwd(arg, res, iwk, wk, 0);
    }
    rows_N(zz[NS], r);
}

/* out_k = 2 s fv_k + (Aqp' y)_k by the costate recursion c_k = G_k'y_k + A'c_{k+1} */
static void gradient(const double *fv, const double *y, double *out)
{
    double c[2][NZ];
    const double *arg[3];
    double *res[2];
    int k, cur = 0;
    rows_N_t(y, c[0]);
    for (k = NS - 1; k >= 0; --k) {
        arg[0] = c[cur];
        arg[1] = y + PDB_RIC_START[k];
        arg[2] = fv + k;
        res[0] = c[1 - cur];
        res[1] = out + k;
        (void)pdb_ric_adj(arg, res, iwk, wk, 0);
        cur = 1 - cur;
    }
}

/* The backward Riccati recursion with row weights W: K_k, Re_k. Returns 0, or -1 on a
 * non-positive pivot. */
static int factor(const double *W)
{
    double P[2][NP];
    const double *arg[2];
    double *res[3];
    int k, i, j, t, a, cur = 0;
    /* P_N = sum W G'G over stage N's rows */
    for (t = 0; t < NP; ++t) P[0][t] = 0.0;
    for (a = PDB_RIC_START[NS]; a < PDB_RIC_START[NS + 1]; ++a) {
        const double *g = PDB_RIC_G + a * NZ;
        t = 0;
        for (i = 0; i < NZ; ++i) {
            const double wg = W[a] * g[i];
            for (j = i; j < NZ; ++j) P[0][t++] += wg * g[j];
        }
    }
    for (k = NS - 1; k >= 0; --k) {
        arg[0] = P[cur];
        arg[1] = W + PDB_RIC_START[k];
        res[0] = P[1 - cur];
        res[1] = Kg[k];
        res[2] = Re + k;
        (void)pdb_ric_factor(arg, res, iwk, wk, 0);
        if (!(Re[k] > 0.0)) {
            return -1;
        }
        cur = 1 - cur;
    }
    return 0;
}

/* The Newton direction for linear terms: per row gr (q = G'gr, r += D gr), per stage the
 * condensed linear term lin (grad). df, dz; dr = the rows' change. */
static void direction(const double *gr, const double *lin)
{
    double p[2][NZ];
    double kff[NS];
    const double *arg[5];
    double *res[2];
    int k, i, cur = 0;
    rows_N_t(gr, p[0]);
    for (k = NS - 1; k >= 0; --k) {
        arg[0] = p[cur];
        arg[1] = Kg[k];
        arg[2] = Re + k;
        arg[3] = lin + k;
        arg[4] = gr + PDB_RIC_START[k];
        res[0] = p[1 - cur];
        res[1] = kff + k;
        (void)pdb_ric_back(arg, res, iwk, wk, 0);
        cur = 1 - cur;
    }
    for (i = 0; i < NZ; ++i) dz[0][i] = 0.0;
    for (k = 0; k < NS; ++k) {
        double s = kff[k];
        for (i = 0; i < NZ; ++i) s += Kg[k][i] * dz[k][i];
        df[k] = s;
        arg[0] = dz[k];
        arg[1] = df + k;
        res[0] = dz[k + 1];
        res[1] = dr + PDB_RIC_START[k];
        (void)pdb_ric_fwd(arg, res, iwk, wk, 0);
    }
    rows_N(dz[NS], dr);
}

/* the largest step in (0, inf] keeping v + a dv >= 0 */
static double max_step(const double *v, const double *dv, double a)
{
    int i;
    for (i = 0; i < M; ++i) {
        if (dv[i] < 0.0) {
            const double s = -v[i] / dv[i];
            if (s < a) a = s;
        }
    }
    return a;
}

/* The Newton direction for complementarity right-hand sides rc_hi, rc_lo (in g_row's
 * place: dt, dlam filled). */
static void newton(const double *rc_hi, const double *rc_lo)
{
    int i;
    for (i = 0; i < M; ++i) {
        g_row[i] = (-rc_hi[i] + l_hi[i] * rp_hi[i]) / t_hi[i]
                 - (-rc_lo[i] - l_lo[i] * rp_lo[i]) / t_lo[i];
    }
    /* the dual residual 2 s f + A'y is zero at the start (f = 0, y = 0) and a Newton step
     * scales it by 1 - alpha: it stays zero (to rounding), so no linear term but g's */
    direction(g_row, zero_ns);
    for (i = 0; i < M; ++i) {
        dt_hi[i] = -rp_hi[i] - dr[i];
        dt_lo[i] = rp_lo[i] + dr[i];
        dl_hi[i] = (-rc_hi[i] - l_hi[i] * dt_hi[i]) / t_hi[i];
        dl_lo[i] = (-rc_lo[i] - l_lo[i] * dt_lo[i]) / t_lo[i];
    }
}

/* The polish from the current iterate; 1 and f_out written when it passes its checks. */
static int polish(double *f_out)
{
    double fp[NS];
    double viol = 0.0, ymax = 1.0, bad = 0.0;
    int i, it, k, converged = 0;
    for (i = 0; i < M; ++i) {
        const int up = l_hi[i] > t_hi[i], dn = l_lo[i] > t_lo[i];
        if (up && dn) {
            return 0;
        }
        act[i] = up ? 1 : (dn ? -1 : 0);
        bact[i] = up ? hi_s[i] : lo_s[i];
        w_row[i] = act[i] ? PDB_RIC_RHO * 2.0 * PDB_S : 0.0;
        yp[i] = act[i] ? l_hi[i] - l_lo[i] : 0.0;
    }
    if (factor(w_row) != 0) {
        return 0;
    }
    memcpy(fp, f, sizeof fp);
    simulate(fp, z, r_row);                     /* then carried along the steps */
    for (it = 0; it < PDB_RIC_POLISH_ITERS; ++it) {
        double emax = 0.0, gmax = 0.0, fmax = 0.0;
        for (i = 0; i < M; ++i) {
            const double e = act[i] ? r_row[i] - bact[i] : 0.0;
            if (fabs(e) > emax) emax = fabs(e);
            g_row[i] = yp[i] + w_row[i] * e;
        }
        /* the gradient of the augmented Lagrangian s f'f + y'e + rho/2 |e|^2 */
        gradient(fp, g_row, pgrad);
        for (k = 0; k < NS; ++k) {
            if (fabs(pgrad[k]) > gmax) gmax = fabs(pgrad[k]);
            if (fabs(fp[k]) > fmax) fmax = fabs(fp[k]);
        }
        fmax *= 2.0 * PDB_S;
        if (emax <= PDB_RIC_EQ_TOL && gmax <= PDB_RIC_STAT_TOL * (fmax > 1.0 ? fmax : 1.0)) {
            converged = 1;
            break;
        }
        /* its Newton step (exact on a quadratic, to rounding), then y += rho e */
        memset(g_row, 0, sizeof g_row);
        direction(g_row, pgrad);
        for (k = 0; k < NS; ++k) fp[k] += df[k];
        for (i = 0; i < M; ++i) {
            r_row[i] += dr[i];
            if (act[i]) yp[i] += w_row[i] * (r_row[i] - bact[i]);
        }
    }
    if (!converged) {
        return 0;
    }
    simulate(fp, z, r_row);
    for (i = 0; i < M; ++i) {
        const double v1 = r_row[i] - hi_s[i], v2 = lo_s[i] - r_row[i];
        if (v1 > viol) viol = v1;
        if (v2 > viol) viol = v2;
        if (fabs(yp[i]) > ymax) ymax = fabs(yp[i]);
        if (act[i] > 0 && -yp[i] > bad) bad = -yp[i];
        if (act[i] < 0 && yp[i] > bad) bad = yp[i];
    }
    for (k = 0; k < NS; ++k) {
        if (!isfinite(fp[k])) {
            return 0;
        }
    }
    if (!(viol <= PDB_RIC_FEAS_TOL && bad <= PDB_RIC_DUAL_TOL * ymax)) {
        return 0;
    }
    memcpy(f_out, fp, sizeof fp);
    return 1;
}

pdb_qp_status_t pdb_qp_solve(const double *l, const double *u, double *f_out, int *iterations)
{
    double mu0, mu, polish_at;
    int i, k, it = 0, spent = 0;   /* spent: the budget's part taken by failed polishes */
    *iterations = 0;
    for (i = 0; i < M; ++i) {
        lo_s[i] = l[PDB_RIC_ROW[i]];
        hi_s[i] = u[PDB_RIC_ROW[i]];
        t_hi[i] = hi_s[i] > PDB_RIC_T0 ? hi_s[i] : PDB_RIC_T0;
        t_lo[i] = -lo_s[i] > PDB_RIC_T0 ? -lo_s[i] : PDB_RIC_T0;
        l_hi[i] = PDB_RIC_L0;
        l_lo[i] = PDB_RIC_L0;
    }
    for (k = 0; k < NS; ++k) f[k] = 0.0;
    mu0 = 0.0;
    for (i = 0; i < M; ++i) mu0 += l_hi[i] * t_hi[i] + l_lo[i] * t_lo[i];
    mu0 /= 2.0 * M;
    if (!isfinite(mu0)) {
        return PDB_QP_NONFINITE;
    }
    polish_at = PDB_RIC_POLISH_MU * mu0;
    for (i = 0; i < M; ++i) r_row[i] = 0.0;      /* A f, updated with the steps */
    for (k = 0; k < NS; ++k) zero_ns[k] = 0.0;
    for (;;) {
        double lmax = 0.0, gap = 0.0, fmax = 0.0, a, mu_aff, sigma;
        mu = 0.0;
        for (i = 0; i < M; ++i) {
            rp_hi[i] = r_row[i] + t_hi[i] - hi_s[i];
            rp_lo[i] = r_row[i] - t_lo[i] - lo_s[i];
            mu += l_hi[i] * t_hi[i] + l_lo[i] * t_lo[i];
            if (l_hi[i] > lmax) lmax = l_hi[i];
            if (l_lo[i] > lmax) lmax = l_lo[i];
            gap += hi_s[i] * l_hi[i] - lo_s[i] * l_lo[i];
        }
        mu /= 2.0 * M;
        for (k = 0; k < NS; ++k) {
            if (!isfinite(f[k])) {
                return PDB_QP_NONFINITE;
            }
            if (fabs(f[k]) > fmax) fmax = fabs(f[k]);
        }
        if (!isfinite(mu)) {
            return PDB_QP_NONFINITE;
        }
        *iterations = it;
        /* a Farkas certificate: A'y = -2 s f along the iterates; checked exactly once seen */
        if (2.0 * PDB_S * fmax <= PDB_RIC_FARKAS_TOL * lmax && gap < -1e-6 * lmax) {
            double aty = 0.0;
            for (i = 0; i < M; ++i) w_row[i] = l_hi[i] - l_lo[i];
            gradient(zero_ns, w_row, pgrad);
            for (k = 0; k < NS; ++k) {
                if (fabs(pgrad[k]) > aty) aty = fabs(pgrad[k]);
            }
            if (aty <= PDB_RIC_FARKAS_TOL * lmax) {
                return PDB_QP_INFEASIBLE;
            }
        }
        if (mu <= polish_at) {
            if (polish(f_out)) {
                return PDB_QP_SOLVED;
            }
            polish_at = mu * 1e-2;
            spent += PDB_RIC_POLISH_COST;        /* bounded work: a failed polish counts */
            simulate(f, z, r_row);               /* the polish used the row scratch */
            for (i = 0; i < M; ++i) {
                rp_hi[i] = r_row[i] + t_hi[i] - hi_s[i];
                rp_lo[i] = r_row[i] - t_lo[i] - lo_s[i];
            }
        }
        if (mu <= PDB_RIC_MU_TOL * mu0) {
            return PDB_QP_FAILED;
        }
        if (it + spent >= max_iter) {
            return PDB_QP_MAXITER;
        }
        ++it;
        for (i = 0; i < M; ++i) w_row[i] = l_hi[i] / t_hi[i] + l_lo[i] / t_lo[i];
        if (factor(w_row) != 0) {
            return PDB_QP_FAILED;
        }
        /* predictor: rc = lam t (dr etc. reuse the row scratch; rc in yp / bact) */
        for (i = 0; i < M; ++i) {
            yp[i] = l_hi[i] * t_hi[i];
            bact[i] = l_lo[i] * t_lo[i];
        }
        newton(yp, bact);
        a = 1.0;
        a = max_step(t_hi, dt_hi, a);
        a = max_step(t_lo, dt_lo, a);
        a = max_step(l_hi, dl_hi, a);
        a = max_step(l_lo, dl_lo, a);
        mu_aff = 0.0;
        for (i = 0; i < M; ++i) {
            mu_aff += (l_hi[i] + a * dl_hi[i]) * (t_hi[i] + a * dt_hi[i])
                    + (l_lo[i] + a * dl_lo[i]) * (t_lo[i] + a * dt_lo[i]);
        }
        mu_aff /= 2.0 * M;
        sigma = mu_aff / mu;
        sigma = sigma * sigma * sigma;
        /* corrector */
        for (i = 0; i < M; ++i) {
            yp[i] = l_hi[i] * t_hi[i] + dl_hi[i] * dt_hi[i] - sigma * mu;
            bact[i] = l_lo[i] * t_lo[i] + dl_lo[i] * dt_lo[i] - sigma * mu;
        }
        newton(yp, bact);
        a = INFINITY;
        a = max_step(t_hi, dt_hi, a);
        a = max_step(t_lo, dt_lo, a);
        a = max_step(l_hi, dl_hi, a);
        a = max_step(l_lo, dl_lo, a);
        a = PDB_RIC_TAU * a;
        if (a > 1.0) a = 1.0;
        for (k = 0; k < NS; ++k) f[k] += a * df[k];
        for (i = 0; i < M; ++i) {
            r_row[i] += a * dr[i];
            t_hi[i] += a * dt_hi[i];
            t_lo[i] += a * dt_lo[i];
            l_hi[i] += a * dl_hi[i];
            l_lo[i] += a * dl_lo[i];
        }
    }
}
