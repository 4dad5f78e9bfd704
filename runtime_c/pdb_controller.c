/*
 * pdb_controller.c: swing-up law (eqs. 9-11), supervisor (Section 4.3) and
 * Algorithm 1, and the planned swing-up's tracking, the same as
 * python/pendubot/reference/{swingup,plan,supervisor,catch,mpc,controller}.py.
 */
#include "pdb_controller.h"

#include <math.h>
#include <string.h>

#include "pdb_model.h"
#include "pdb_qp.h"

#define PDB_PI 3.14159265358979323846

static double wrap(double a)
{
    /* (a + pi) mod 2 pi - pi, into [-pi, pi), as numpy's % does */
    double r = fmod(a + PDB_PI, 2.0 * PDB_PI);
    if (r < 0.0) {
        r += 2.0 * PDB_PI;
    }
    return r - PDB_PI;
}

static double clamp(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* The compensation's start at a hand-over (and pdb_set_history): the observer's
 * estimates and its last state go; the arm's Coulomb estimate, the rig's, stays. */
static void comp_restart(pdb_ws_t *ws)
{
    ws->comp_d = 0.0;
    ws->comp_fit_offset = 0.0;
    ws->comp_intent = 0.0;
    ws->comp_valid = 0;
}

static double sgn(double v)
{
    return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static double rate_limited(double u, double u_prev)
{
    u = clamp(u, PDB_U_MIN, PDB_U_MAX);
    return clamp(u, u_prev + PDB_DU_MIN, u_prev + PDB_DU_MAX);
}

static double pendulum_energy(const double y[4])
{
    const casadi_real *arg[PDB_ENERGY_PENDULUM_SZ_ARG + 1];
    casadi_real *res[PDB_ENERGY_PENDULUM_SZ_RES + 1];
    casadi_int iw[PDB_ENERGY_PENDULUM_SZ_IW + 1];
    casadi_real w[PDB_ENERGY_PENDULUM_SZ_W + 1];
    double e = 0.0;
    arg[0] = y;
    res[0] = &e;
    (void)pdb_energy_pendulum(arg, res, iw, w, 0);
    return e;
}

#if PDB_SW_LAW_REGULATED
/* The regulated law's surplus adaptation (swingup.py, SurplusState.update). */
static double surplus_update(pdb_ws_t *ws, const double y[4])
{
    double w = y[1] + y[3];
    double d = wrap(y[0] + y[2] - PDB_PEND_REF);
    if (ws->sw_valid) {
        if (ws->sw_w_prev * w < 0.0 && fabs(d) >= PDB_ENTER_PEND && fabs(d) < PDB_SW_SURPLUS_WINDOW) {
            double inc = PDB_SW_SURPLUS_STEP;
            double s;
            if (PDB_SW_SURPLUS_GAIN > 0.0) {
                double missing = (PDB_SW_E_TARGET + ws->sw_surplus) - pendulum_energy(y);
                inc += PDB_SW_SURPLUS_GAIN * (missing > 0.0 ? missing : 0.0);
            }
            s = ws->sw_surplus + inc;
            ws->sw_surplus = s < PDB_SW_SURPLUS_MAX ? s : PDB_SW_SURPLUS_MAX;
        } else if (ws->sw_d_prev * d < 0.0 && fabs(d) < PDB_PI / 2.0 && fabs(w) >= PDB_ENTER_DPEND) {
            double s = ws->sw_surplus - PDB_SW_SURPLUS_STEP;
            ws->sw_surplus = s > PDB_SW_SURPLUS_MIN ? s : PDB_SW_SURPLUS_MIN;
        }
    }
    ws->sw_w_prev = w;
    ws->sw_d_prev = d;
    ws->sw_valid = 1;
    return ws->sw_surplus;
}
#endif

static double swingup_torque(const double y[4], double surplus)
{
    double e = pendulum_energy(y);
    double w = y[1] + y[3];
    double c = PDB_SW_GEOMETRY_RELATIVE ? -cos(y[2]) : cos(y[0] + y[2] - PDB_PEND_REF);
    double phi = wrap(y[0] - PDB_Q1_REF);
#if PDB_SW_LAW_REGULATED
    double centring = -PDB_SW_ARM_KP * phi - PDB_SW_ARM_KD * y[1];
    double err = (PDB_SW_E_TARGET + surplus) - e;
    double pump = ((PDB_SW_KPUMP > 0.0 && err > 0.0) ? PDB_SW_KPUMP : PDB_SW_KS) * err * sgn(w * c);
    double u;
#if PDB_SW_CENTRING_YIELD
    double share = fabs(pump) / PDB_SW_USAT;
    centring *= 1.0 - (share < 1.0 ? share : 1.0);
#endif
    u = clamp(pump + centring, -PDB_SW_USAT, PDB_SW_USAT);
    if (PDB_SW_APPROACH > 0.0 && fabs(wrap(y[0] + y[2] - PDB_PEND_REF)) < PDB_SW_APPROACH) {
        u = clamp(-PDB_SW_APPROACH_KP * phi - PDB_SW_APPROACH_KD * y[1], -PDB_SW_USAT, PDB_SW_USAT);
    }
#else
    double u = clamp(PDB_SW_KS * (PDB_SW_E_TARGET - e) * sgn(w * c) - PDB_SW_ARM_KP * phi - PDB_SW_ARM_KD * y[1],
                     -PDB_SW_USAT, PDB_SW_USAT);
    (void)surplus;
#endif
    double excess = fabs(phi) - PDB_SW_ARM_LIMIT;
    if (excess > 0.0 && u * phi >= 0.0) {
        double m = PDB_SW_ARM_GAIN * excess;
        u = -sgn(phi) * (m < PDB_SW_USAT ? m : PDB_SW_USAT);
    }
    return u;
}

#if PDB_PLAN_LEN > 0
#ifndef PDB_PLAN_RUNGS
#define PDB_PLAN_RUNGS 1   /* the data of a design without alternates (export.ladder_ints) */
#define PDB_PLAN_MAIN_RUNG 0
#endif
#ifndef PDB_PLAN_CLIMB_MARGIN
#define PDB_PLAN_CLIMB_MARGIN 0.0   /* (export.ladder_scalars: with alternates only) */
#endif

/* The plan of rung r (the ladder in ascending order of pendulum friction: the
 * alternates, the main plan at PDB_PLAN_MAIN_RUNG): its length, states ((len + 1) x 4),
 * torques and gains (len x 4). */
static int plan_rung(int r, const double **x, const double **u, const double **k)
{
#if PDB_PLAN_RUNGS > 1
    /* a rung outside the ladder (a workspace not from pdb_init/pdb_reset): the main plan */
    if (r >= 0 && r < PDB_PLAN_RUNGS && r != PDB_PLAN_MAIN_RUNG) {
        int a = r < PDB_PLAN_MAIN_RUNG ? r : r - 1;
        int s = PDB_LADDER_START[a];
        *x = PDB_LADDER_X + 4 * (s + a);
        *u = PDB_LADDER_U + s;
        *k = PDB_LADDER_K + 4 * s;
        return PDB_LADDER_LEN[a];
    }
#else
    (void)r;
#endif
    *x = PDB_PLAN_X;
    *u = PDB_PLAN_U;
    *k = PDB_PLAN_K;
    return PDB_PLAN_LEN;
}

/* A swing-up left its plan (the abort, or the end without a catch) at state y: the
 * pendulum's energy short of the equilibrium's plus PDB_PLAN_CLIMB_MARGIN, the rung
 * above (a plan for more pendulum friction; past the top, the main plan again); not
 * short (it went over, or passed too fast to be caught), the rung below, at the bottom
 * it stays (plan.py, PlanTracker._climb). */
static void plan_climb(pdb_ws_t *ws, const double y[4])
{
    if (PDB_PLAN_RUNGS < 2) {
        return;
    }
    if (pendulum_energy(y) < PDB_PEND_E_REF + PDB_PLAN_CLIMB_MARGIN) {
        ws->plan_rung = ws->plan_rung < PDB_PLAN_RUNGS - 1 ? ws->plan_rung + 1 : PDB_PLAN_MAIN_RUNG;
    } else if (ws->plan_rung > 0) {
        --ws->plan_rung;
    }
}

/* The planned swing-up's tracking (python/pendubot/reference/plan.py, PlanTracker):
 * the torque of sample ws->plan_k of rung ws->plan_rung's plan and 1, or 0 when off
 * the plan (ws->plan_k = -1). */
static int plan_torque(pdb_ws_t *ws, const double y[4], double *u)
{
    const double *px;
    const double *pu;
    const double *pk;
    double e[4];
    double v;
    int i;
    int k;
    int len = plan_rung(ws->plan_rung, &px, &pu, &pk);
    if (ws->plan_k < 0 && fabs(wrap(y[0] - PDB_START_Q1)) < PDB_PLAN_START_ANGLE
        && fabs(wrap(y[2] - PDB_START_Q2)) < PDB_PLAN_START_ANGLE && fabs(y[1]) < PDB_PLAN_START_RATE
        && fabs(y[3]) < PDB_PLAN_START_RATE) {
        ws->plan_k = 0;
    }
    if (ws->plan_k < 0) {
        return 0;
    }
    k = ws->plan_k;
    if (k >= len) {
        plan_climb(ws, y);
        ws->plan_k = -1;
        return 0;
    }
    e[0] = wrap(y[0] - px[4 * k]);
    e[1] = y[1] - px[4 * k + 1];
    e[2] = wrap(y[2] - px[4 * k + 2]);
    e[3] = y[3] - px[4 * k + 3];
    if (fabs(e[0]) > PDB_PLAN_ABORT || fabs(e[2]) > PDB_PLAN_ABORT) {
        plan_climb(ws, y);
        ws->plan_k = -1;
        return 0;
    }
    v = pu[k];
    for (i = 0; i < 4; ++i) {
        v += pk[4 * k + i] * e[i];
    }
    ws->plan_k = k + 1;
    *u = rate_limited(v, ws->u_prev);
    return 1;
}
#endif

#if PDB_COMP_OBSERVER || PDB_COMP_FEEDFORWARD
#define PDB_COMPENSATE 1
static double dot(const double *a, const double *b, int n);

/* Friction and offset compensation (python/pendubot/reference/compensation.py): the
 * Coulomb feedforward on the balancing law's direction minus the disturbance
 * observer's estimate, at the MPC state ws->x of this balancing step; u_prev the
 * torque applied at the last. */
static double comp_torque(pdb_ws_t *ws, double u_prev)
{
    double ff = 0.0;
#if PDB_COMP_OBSERVER
    int i, j;
    if (ws->comp_valid) {
        double r = 0.0;
        int finite;
        for (i = 0; i < 4; ++i) {
            double pred = PDB_KF_BD[i] * u_prev;
            for (j = 0; j < 4; ++j) {
                pred += PDB_KF_AD[4 * i + j] * ws->comp_e_prev[j];
            }
            r += PDB_COMP_BD[i] * (ws->x[i] - pred);
        }
        /* states near overflow make r inf - inf: no update (the estimates outlive the
         * hand-over, and clamp would keep a NaN) */
        finite = isfinite(r);
        r = clamp(r, -PDB_COMP_LIMIT, PDB_COMP_LIMIT);
        if (finite) {
#if PDB_COMP_ESTIMATE
            /* the joint fit r = a - c s on the smooth sign of the arm's mean rate */
            double s = tanh(0.5 * (ws->x[1] + ws->comp_e_prev[1]) / PDB_COMP_COULOMB_WIDTH);
            double err = r - (ws->comp_fit_offset - ws->comp_coulomb * s);
#endif
            ws->comp_d = clamp(ws->comp_d + PDB_COMP_GAIN * (r - ws->comp_d), -PDB_COMP_LIMIT, PDB_COMP_LIMIT);
#if PDB_COMP_ESTIMATE
            ws->comp_fit_offset = clamp(ws->comp_fit_offset + PDB_COMP_GAIN * err,
                                        -PDB_COMP_LIMIT, PDB_COMP_LIMIT);
            ws->comp_coulomb = clamp(ws->comp_coulomb - PDB_COMP_COULOMB_GAIN * s * err,
                                     0.0, PDB_COMP_COULOMB_MAX);
#endif
        }
    }
    for (i = 0; i < 4; ++i) {
        ws->comp_e_prev[i] = ws->x[i];
    }
    ws->comp_valid = 1;
#else
    (void)u_prev;
#endif
#if PDB_COMP_FEEDFORWARD
    {
        double u_lq = dot(PDB_K, ws->x, PDB_N_STATE);
#if PDB_COMP_INTENT_FILTER
        /* on an estimator's state the law's torque carries its noise: low-passed, the
         * sign flips less (the first step after a hand-over starts from 0) */
        ws->comp_intent = ws->comp_intent + PDB_COMP_INTENT_GAIN * (u_lq - ws->comp_intent);
#else
        ws->comp_intent = u_lq;
#endif
        if (ws->comp_coulomb > 0.0) {
            ff = ws->comp_coulomb * tanh(ws->comp_intent / PDB_COMP_COULOMB_INTENT);
        }
    }
#endif
    return ff - ws->comp_d;
}
#else
#define PDB_COMPENSATE 0
#endif

static double lq_cost(const double y[4])
{
    double e[4];
    double c = 0.0;
    int i, j;
    e[0] = wrap(y[0] - PDB_Q1_REF);
    e[1] = y[1];
    e[2] = wrap(y[2] - PDB_Q2_REF);
    e[3] = y[3];
    for (i = 0; i < 4; ++i) {
        for (j = 0; j < 4; ++j) {
            c += e[i] * PDB_P4[4 * i + j] * e[j];
        }
    }
    return c;
}

#if PDB_CATCH_STEPS > 0
static void model_f(const double z[4], double u, double dz[4])
{
    const casadi_real *arg[PDB_F_SZ_ARG + 1];
    casadi_real *res[PDB_F_SZ_RES + 1];
    casadi_int iw[PDB_F_SZ_IW + 1];
    casadi_real w[PDB_F_SZ_W + 1];
    arg[0] = z;
    arg[1] = &u;
    res[0] = dz;
    (void)pdb_f(arg, res, iw, w, 0);
}

static int in_catch_box(const double y[4])
{
    return fabs(wrap(y[0] - PDB_Q1_REF)) < PDB_CATCH_BOX * PDB_EXIT_Q1
           && fabs(wrap(y[0] + y[2] - PDB_PEND_REF)) < PDB_CATCH_BOX * PDB_EXIT_PEND
           && fabs(y[1] + y[3]) < PDB_CATCH_BOX * PDB_EXIT_DPEND;
}

/* The predictive catch check (python/pendubot/reference/catch.py): PDB_CATCH_STEPS
 * samples of the nominal model (RK4, PDB_CATCH_SUBSTEPS per sample) under the
 * LQ law, clipped to PDB_CATCH_TORQUE of the torque bounds and rate-limited,
 * must stay in PDB_CATCH_BOX of the exit box (and end below PDB_CATCH_COST). A fixed number of model evaluations: bounded time. */
static int catch_ok(const double y[4], double u_prev)
{
    double z[4], k1[4], k2[4], k3[4], k4[4], t[4], e[PDB_N_STATE];
    const double dt = PDB_T / (double)PDB_CATCH_SUBSTEPS;
    double eps = 0.0;
    int k, j, i;
    (void)eps;
    memcpy(z, y, sizeof z);
    for (k = 0; k < PDB_CATCH_STEPS; ++k) {
        double u;
        e[0] = wrap(z[0] - PDB_Q1_REF);
        e[1] = z[1];
        e[2] = wrap(z[2] - PDB_Q2_REF);
        e[3] = z[3];
        u = 0.0;
        for (i = 0; i < 4; ++i) {
            u += PDB_K[i] * e[i];
        }
#if PDB_INTEGRAL
        u += PDB_K[4] * eps;
        eps = clamp(eps + e[0], -PDB_INTEGRAL_LIMIT, PDB_INTEGRAL_LIMIT);
#endif
        u = clamp(clamp(u, PDB_CATCH_TORQUE * PDB_U_MIN, PDB_CATCH_TORQUE * PDB_U_MAX),
                  u_prev + PDB_DU_MIN, u_prev + PDB_DU_MAX);
        u_prev = u;
        for (j = 0; j < PDB_CATCH_SUBSTEPS; ++j) {
            model_f(z, u, k1);
            for (i = 0; i < 4; ++i) {
                t[i] = z[i] + 0.5 * dt * k1[i];
            }
            model_f(t, u, k2);
            for (i = 0; i < 4; ++i) {
                t[i] = z[i] + 0.5 * dt * k2[i];
            }
            model_f(t, u, k3);
            for (i = 0; i < 4; ++i) {
                t[i] = z[i] + dt * k3[i];
            }
            model_f(t, u, k4);
            for (i = 0; i < 4; ++i) {
                z[i] = z[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        if (!all_finite(z, 4) || !in_catch_box(z)) {
            return 0;
        }
    }
    return PDB_CATCH_COST <= 0.0 || lq_cost(z) < PDB_CATCH_COST;
}
#endif

/* Balancing from any mode inside the enter box; a fall (out of the exit box) goes
 * to the swing-up; otherwise the mode stays. */
static int next_mode(int mode, const double y[4])
{
    double a = fabs(wrap(y[0] - PDB_Q1_REF));
    double p = fabs(wrap(y[0] + y[2] - PDB_PEND_REF));
    double w = fabs(y[1] + y[3]);
    if (mode != PDB_MODE_BALANCING) {
        int in = a < PDB_ENTER_Q1 && p < PDB_ENTER_PEND && w < PDB_ENTER_DPEND
                 && (PDB_ENTER_COST <= 0.0 || lq_cost(y) < PDB_ENTER_COST);
        return in ? PDB_MODE_BALANCING : mode;
    }
    return (a < PDB_EXIT_Q1 && p < PDB_EXIT_PEND && w < PDB_EXIT_DPEND) ? PDB_MODE_BALANCING
                                                                        : PDB_MODE_SWINGUP;
}

#if PDB_RECOVERY
/* The rest box about hanging, where the brake ends and the swing-up starts again. */
static int at_rest(const double y[4])
{
    return fabs(wrap(y[0] - PDB_START_Q1)) < PDB_REC_REST_ANGLE
           && fabs(wrap(y[2] - PDB_START_Q2)) < PDB_REC_REST_ANGLE
           && fabs(y[1]) < PDB_REC_REST_RATE && fabs(y[3]) < PDB_REC_REST_RATE;
}

/* The brake: an arm PD toward hanging, within the torque and rate bounds. */
static double brake_torque(const double y[4], double u_prev)
{
    return rate_limited(-PDB_REC_BRAKE_KP * wrap(y[0] - PDB_START_Q1) - PDB_REC_BRAKE_KD * y[1], u_prev);
}
#endif

static double dot(const double *a, const double *b, int n)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        s += a[i] * b[i];
    }
    return s;
}

/* 1 when lo - tol <= AQP f <= hi + tol for every row */
static int rows_feasible(pdb_ws_t *ws, const double *f, double tol)
{
    int i;
    for (i = 0; i < PDB_N_ROWS; ++i) {
        double r = dot(&PDB_AQP[i * PDB_N], f, PDB_N);
        if (r < ws->l[i] - tol || r > ws->u[i] + tol) {
            return 0;
        }
    }
    return 1;
}


pdb_status_t pdb_reset(pdb_ws_t *ws)
{
    if (ws == NULL) {
        return PDB_ERR_ARG;
    }
    memset(ws, 0, sizeof *ws);
    ws->mode = PDB_MODE_SWINGUP;
    ws->plan_k = -1;
#if PDB_PLAN_LEN > 0
    ws->plan_rung = PDB_PLAN_MAIN_RUNG;
#endif
    ws->comp_coulomb = PDB_COMP_COULOMB1;
    pdb_est_reset(&ws->est);
    pdb_qp_reset();
    return PDB_OK;
}

pdb_status_t pdb_init(pdb_ws_t *ws)
{
    return pdb_reset(ws);
}

pdb_status_t pdb_set_history(pdb_ws_t *ws, int mode, double u_prev, double eps)
{
    if (ws == NULL || (mode != PDB_MODE_SWINGUP && mode != PDB_MODE_BALANCING
                       && (!PDB_RECOVERY || mode != PDB_MODE_BRAKE))
        || !isfinite(u_prev) || !isfinite(eps) || u_prev < PDB_U_MIN || u_prev > PDB_U_MAX) {
        return PDB_ERR_ARG;
    }
    ws->mode = mode;
    ws->u_prev = u_prev;
    ws->eps = clamp(eps, -PDB_INTEGRAL_LIMIT, PDB_INTEGRAL_LIMIT);
    ws->plan_k = -1;
    ws->sw_steps = 0;
    comp_restart(ws);
    return PDB_OK;
}

const double *pdb_perturbations(const pdb_ws_t *ws)
{
    return ws == NULL ? NULL : ws->f_prev;
}

int pdb_n_perturbations(void)
{
    return PDB_N;
}

int pdb_plan_rung(const pdb_ws_t *ws)
{
    return ws == NULL ? -1 : ws->plan_rung;
}

pdb_status_t pdb_set_max_iter(int max_iter)
{
    if (max_iter < 1) {
        return PDB_ERR_ARG;
    }
    return pdb_qp_set_max_iter(max_iter) == 0 ? PDB_OK : PDB_ERR_ARG;
}

/* Algorithm 1 at the deviation state ws->x and last torque u_prev (in the MPC's own
 * torque, without the compensation); returns the status, sets *u and info. */
static pdb_status_t mpc_solve(pdb_ws_t *ws, double u_prev, double *u, pdb_info_t *info)
{
    double kx = dot(PDB_K, ws->x, PDB_N_STATE);
    int i, feasible0 = 1;
    pdb_qp_status_t st;
    pdb_status_t status;
    for (i = 0; i < PDB_N_ROWS; ++i) {
        double off = dot(&PDB_LX[i * PDB_N_STATE], ws->x, PDB_N_STATE) + PDB_LU[i] * u_prev;
        ws->l[i] = PDB_LO[i] - off;
        ws->u[i] = PDB_HI[i] - off;
        if (ws->l[i] > 0.0 || ws->u[i] < 0.0) {
            feasible0 = 0;
        }
    }
    if (feasible0) {  /* f = 0 is feasible: with cost s f'f it is the exact optimum */
        memset(ws->f_prev, 0, sizeof ws->f_prev);
        ws->qp_warm = 0;   /* the working set, if any, is older than one sample */
        info->shortcut = 1;
        *u = kx;
        return PDB_OK;
    }
    if (PDB_QP_WARM_SHIFT && ws->qp_warm) {
        pdb_qp_shift();   /* the last solve was one sample ago */
    }
    st = pdb_qp_solve(ws->l, ws->u, ws->f_qp, &info->iterations);
    if (st == PDB_QP_SOLVED) {
        memcpy(ws->f_prev, ws->f_qp, sizeof ws->f_prev);
        ws->qp_warm = 1;
        /* the QP meets its bounds to the solver tolerance; the torque meets them exactly */
        *u = rate_limited(kx + ws->f_prev[0], u_prev);
        return PDB_OK;
    }
    status = st == PDB_QP_MAXITER ? PDB_ERR_QP_MAXITER
             : st == PDB_QP_INFEASIBLE ? PDB_ERR_QP_INFEASIBLE
             : st == PDB_QP_NONFINITE ? PDB_ERR_QP_NONFINITE : PDB_ERR_QP_FAILED;
    /* fallback: the shifted tail if it is still feasible, else the saturated LQ law */
    memmove(ws->f_prev, ws->f_prev + 1, (PDB_N - 1) * sizeof ws->f_prev[0]);
    ws->f_prev[PDB_N - 1] = 0.0;
    if (rows_feasible(ws, ws->f_prev, PDB_FEAS_TOL)) {
        info->fallback = PDB_FALLBACK_SHIFTED_TAIL;
        *u = rate_limited(kx + ws->f_prev[0], u_prev);
    } else {
        memset(ws->f_prev, 0, sizeof ws->f_prev);
        info->fallback = PDB_FALLBACK_SATURATED_LQ;
        *u = rate_limited(kx, u_prev);
    }
    pdb_qp_reset();
    ws->qp_warm = 0;
    return status;
}

/* The torque outside balancing: the plan, else the energy law (with PDB_RECOVERY:
 * for PDB_REC_ENERGY_STEPS at most, and not while the pendulum spins), else the
 * brake until the rest box. Moves ws->mode between SWINGUP and BRAKE. */
static double recover_torque(pdb_ws_t *ws, const double y[4])
{
    double out;
    (void)ws;   /* the paper's law alone (no plan, no recovery, no surplus) does not use it */
#if PDB_RECOVERY
    if (ws->mode == PDB_MODE_BRAKE) {
        if (!at_rest(y)) {
            return brake_torque(y, ws->u_prev);
        }
        ws->mode = PDB_MODE_SWINGUP;   /* the known phase: the plan's start, or a fresh energy law */
        ws->sw_steps = 0;
    }
#endif
#if PDB_PLAN_LEN > 0
    if (plan_torque(ws, y, &out)) {
        ws->sw_valid = 0;   /* the energy law's last rate is stale after the plan */
        ws->sw_steps = 0;
        return out;
    }
#endif
#if PDB_RECOVERY
    if (ws->sw_steps >= PDB_REC_ENERGY_STEPS
        || pendulum_energy(y) > PDB_SW_E_TARGET + ws->sw_surplus + PDB_REC_BRAKE_ENERGY) {
        ws->mode = PDB_MODE_BRAKE;   /* not converging (no catch within its time), or spinning */
        ws->sw_valid = 0;
        return brake_torque(y, ws->u_prev);
    }
    ++ws->sw_steps;
#endif
    /* a saturated sign law: the rate bound is the MPC's; the torque bounds hold always */
#if PDB_SW_LAW_REGULATED
    out = clamp(swingup_torque(y, surplus_update(ws, y)), PDB_U_MIN, PDB_U_MAX);
#else
    out = clamp(swingup_torque(y, 0.0), PDB_U_MIN, PDB_U_MAX);
#endif
    return out;
}

pdb_status_t pdb_step(pdb_ws_t *ws, const double y[4], double *u, pdb_info_t *info)
{
    pdb_status_t status = PDB_OK;
    double out;
    int mode;
    if (ws == NULL || y == NULL || u == NULL || info == NULL) {
        return PDB_ERR_ARG;
    }
    memset(info, 0, sizeof *info);
    if (!all_finite(y, 4)) {
        out = rate_limited(0.0, ws->u_prev);
        info->mode = ws->mode;
        info->status = PDB_ERR_NONFINITE;
        info->fallback = PDB_FALLBACK_HOLD_RAMP;
        ws->u_prev = out;
        ws->comp_valid = 0;   /* the observer's next residual has no last state */
        *u = out;
        return PDB_ERR_NONFINITE;
    }
    mode = next_mode(ws->mode, y);
#if PDB_CATCH_STEPS > 0
    if (mode == PDB_MODE_BALANCING && ws->mode != PDB_MODE_BALANCING && !catch_ok(y, ws->u_prev)) {
        mode = ws->mode;
    }
#endif
    if (mode == PDB_MODE_BALANCING && ws->mode != PDB_MODE_BALANCING) {
        ws->eps = 0.0;
        ws->sw_valid = 0;   /* the surplus's last rate is stale after balancing */
        ws->plan_k = -1;
        comp_restart(ws);
        memset(ws->f_prev, 0, sizeof ws->f_prev);
        ws->qp_warm = 0;
        pdb_qp_reset();
    }
    if (mode != ws->mode) {
        ws->sw_steps = 0;   /* a fall or a catch: the energy law's time starts again */
    }
    ws->mode = mode;
    if (mode != PDB_MODE_BALANCING) {
        out = recover_torque(ws, y);
        mode = ws->mode;
    } else {
        ws->x[0] = wrap(y[0] - PDB_Q1_REF);
        ws->x[1] = y[1];
        ws->x[2] = wrap(y[2] - PDB_Q2_REF);
        ws->x[3] = y[3];
#if PDB_INTEGRAL
        ws->x[4] = ws->eps;
#endif
#if PDB_COMPENSATE
        {
            /* the MPC plans in its own torque: the sum's rate bound holds from u_prev */
            double comp = comp_torque(ws, ws->u_prev);
            status = mpc_solve(ws, ws->u_prev - comp, &out, info);
            out = rate_limited(out + comp, ws->u_prev);
        }
#else
        status = mpc_solve(ws, ws->u_prev, &out, info);
#endif
#if PDB_INTEGRAL
        /* the wrapped deviation, as the state is: a multi-turn encoder must not wind it up */
        ws->eps = clamp(ws->eps + ws->x[0], -PDB_INTEGRAL_LIMIT, PDB_INTEGRAL_LIMIT);
#endif
    }
    if (!isfinite(out)) {  /* unreachable by construction; a last guard */
        out = rate_limited(0.0, ws->u_prev);
    }
    info->mode = mode;
    info->status = (int)status;
    ws->u_prev = out;
    *u = out;
    return status;
}

pdb_status_t pdb_step_angles(pdb_ws_t *ws, const double q[2], double *u, pdb_info_t *info)
{
    double x[4];
    double u_prev;
    pdb_status_t st;
    if (ws == NULL || q == NULL || u == NULL || info == NULL) {
        return PDB_ERR_ARG;
    }
    u_prev = ws->u_prev;
    ws->est.coulomb = ws->comp_coulomb;   /* the friction the EKF models (PDB_EST_COULOMB) */
    pdb_est_measure(&ws->est, q, u_prev, x);
    st = pdb_step(ws, x, u, info);
    info->rejected = ws->est.missing;
    pdb_est_after_step(&ws->est, *u, info->mode, u_prev);
    return st;
}

const double *pdb_estimate(const pdb_ws_t *ws)
{
    return ws == NULL ? NULL : ws->est.x_hat;
}

const char *pdb_status_str(int status)
{
    switch (status) {
    case PDB_OK: return "ok";
    case PDB_ERR_NONFINITE: return "non-finite measurement (or too many angle samples missing): torque ramped toward 0";
    case PDB_ERR_QP_MAXITER: return "QP iteration cap reached: fallback applied";
    case PDB_ERR_QP_INFEASIBLE: return "QP infeasible: fallback applied";
    case PDB_ERR_QP_NONFINITE: return "QP returned a non-finite value: fallback applied";
    case PDB_ERR_QP_FAILED: return "QP solver failed: fallback applied";
    case PDB_ERR_ARG: return "NULL argument or invalid value";
    default: return "unknown status";
    }
}

size_t pdb_ws_size(void)
{
    return sizeof(pdb_ws_t);
}

const char *pdb_design_hash(void)
{
    return PDB_DESIGN_HASH;
}
