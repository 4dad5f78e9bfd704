/*
 * pdb_nmpc.c: the SQP real-time iteration of pdb_nmpc.h (the C port of
 * python/pendubot/nmpc/rti.py: build_qp, Rti.shift/prepare/feedback).
 *
 * QP of one Gauss-Newton step in the deltas around the guess (Zb, Vb), per stage k < PDB_NMPC_N:
 *   Q_k = diag(2 Q, 2 R), S_k = 2 R e_5', R_k = 2 R, q_k = (2 Q (x_k - x_r), 2 R (u_k - u_r)),
 *   r_k = 2 R (u_k - u_r), u_k = Zb_k[4] + Vb_k;  A_k = [dF/dx dF/du; 0 1], B_k = [dF/du; 1],
 *   b_k = Fa(Zb_k, Vb_k) - Zb_{k+1};  rows (qp.two_sided_rows' order: upper sides, then lower)
 *   u_min <= u_k + dz_k[4] + dv_k <= u_max, du_min <= Vb_k + dv_k <= du_max,
 *   x_min <= x_k + dx_k <= x_max (k >= 1, finite sides only);
 * stage N: Q_N = diag(2 P, 0), q_N = (2 P (x_N - x_r), 0), the box rows.
 *
 * The tangent feedback (pdb_nmpc.h): the QP above solved in the preparation with dz_0 = 0 at
 * the predicted z_0; the measurement's dz_0 then moves the solution along the QP's
 * sensitivity, dv_k = K_k dz_k, dz_{k+1} = A_k dz_k + B_k dv_k: the Newton system's at the
 * IPM's last iterate, whose barrier weights lam / t (large on a row active at the solution,
 * small on one inactive) stand for the active set, so no QP is solved on the measurement.
 */
#include "pdb_nmpc.h"

#include <math.h>
#include <string.h>

#include "pdb_nmpc_model.h"

#define NX PDB_NMPC_NX
#define NZ PDB_NMPC_NZ

size_t pdb_nmpc_ws_size(void) { return sizeof(pdb_nmpc_ws_t); }
int pdb_nmpc_horizon(void) { return PDB_NMPC_N; }
const double *pdb_nmpc_guess_z(const pdb_nmpc_ws_t *ws) { return ws ? &ws->Zb[0][0] : NULL; }
const double *pdb_nmpc_guess_v(const pdb_nmpc_ws_t *ws) { return ws ? ws->Vb : NULL; }
const pdb_ocp_qp_sol_t *pdb_nmpc_qp_solution(const pdb_nmpc_ws_t *ws) { return ws ? &ws->sol : NULL; }
const pdb_ocp_qp_t *pdb_nmpc_qp(const pdb_nmpc_ws_t *ws) { return ws ? &ws->qp : NULL; }

const char *pdb_nmpc_status_str(int status)
{
    switch (status) {
    case PDB_NMPC_OK: return "ok";
    case PDB_NMPC_QP_MAXITER: return "QP at its iteration cap (iterate taken)";
    case PDB_NMPC_QP_NUMERICAL: return "QP numerical failure: previous plan's torque";
    case PDB_NMPC_QP_INFEASIBLE: return "QP infeasible: previous plan's torque";
    case PDB_NMPC_ERR_NONFINITE: return "measurement or reference not finite: previous plan's torque";
    case PDB_NMPC_ERR_ARG: return "bad argument or call order";
    case PDB_NMPC_QP_BADARG: return "QP data not finite: previous plan's torque";
    default: return "unknown status";
    }
}

static int all_finite(const double *a, int n)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(a[i])) return 0;
    return 1;
}

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* The rows of stage k: (Gz, Gv) constant, the number of rows; upper sides first. */
static int stage_rows(int k, double *Gz, double *Gv)
{
    int n = 0, i, side;
    for (side = 0; side < 2; ++side) {          /* 0: upper (+row), 1: lower (-row) */
        const double sg = side == 0 ? 1.0 : -1.0;
        if (k < PDB_NMPC_N) {
            memset(Gz + n * NZ, 0, NZ * sizeof *Gz);   /* u = z[4] + v */
            Gz[n * NZ + NX] = sg;
            Gv[n++] = sg;
            memset(Gz + n * NZ, 0, NZ * sizeof *Gz);   /* v */
            Gv[n++] = sg;
        }
        if (k >= 1 && PDB_NMPC_HAS_BOX)
            for (i = 0; i < NX; ++i)
                if (side == 0 ? pdb_nmpc_x_max_on[i] : pdb_nmpc_x_min_on[i]) {
                    memset(Gz + n * NZ, 0, NZ * sizeof *Gz);
                    Gz[n * NZ + i] = sg;
                    Gv[n++] = 0.0;
                }
    }
    return n;
}

/* The plan's margin at stage k: u_tighten, ramped in at the slower rate bound a stage
 * (min(u_tighten, k r), r = min(-du_min, du_max)) so that a torque at a bound at stage 0
 * can always reach the tightened bounds: without the ramp a margin above 2 r makes the
 * QP infeasible whenever u_prev is at a bound. */
static double tighten(int k)
{
    const double r = -PDB_NMPC_DU_MIN < PDB_NMPC_DU_MAX ? -PDB_NMPC_DU_MIN : PDB_NMPC_DU_MAX;
    const double t = (double)k * r;
    return t < PDB_NMPC_U_TIGHTEN ? t : PDB_NMPC_U_TIGHTEN;
}

/* h of stage k at the guess (the same order as stage_rows). */
static void stage_h(const pdb_nmpc_ws_t *ws, int k, double *h)
{
    int n = 0, i, side;
    for (side = 0; side < 2; ++side) {
        if (k < PDB_NMPC_N) {
            const double uk = ws->Zb[k][NX] + ws->Vb[k];
            const double tk = tighten(k);   /* the plan's margin */
            if (side == 0) {
                h[n++] = PDB_NMPC_U_MAX - tk - uk;
                h[n++] = PDB_NMPC_DU_MAX - ws->Vb[k];
            } else {
                h[n++] = -(PDB_NMPC_U_MIN + tk - uk);
                h[n++] = -(PDB_NMPC_DU_MIN - ws->Vb[k]);
            }
        }
        if (k >= 1 && PDB_NMPC_HAS_BOX)
            for (i = 0; i < NX; ++i) {
                if (side == 0 && pdb_nmpc_x_max_on[i]) h[n++] = pdb_nmpc_x_max[i] - ws->Zb[k][i];
                if (side == 1 && pdb_nmpc_x_min_on[i]) h[n++] = -(pdb_nmpc_x_min[i] - ws->Zb[k][i]);
            }
    }
}

/* The cost's gradients at the guess for ws->ref (q_k, r_k; q_N with P). */
static void gradients(pdb_nmpc_ws_t *ws)
{
    const double *Mq;
    double dx[NX];
    int k, i, j;
    for (k = 0; k <= PDB_NMPC_N; ++k) {
        Mq = (k < PDB_NMPC_N) ? ws->Qw : ws->P;
        for (i = 0; i < NX; ++i) dx[i] = ws->Zb[k][i] - ws->ref.x[i];
        for (i = 0; i < NX; ++i) {
            double s = 0.0;
            for (j = 0; j < NX; ++j) s += (2.0 * Mq[i * NX + j]) * dx[j];
            ws->qp.q[k][i] = s;
        }
        if (k < PDB_NMPC_N) {
            const double gu = 2.0 * ws->Rw * (ws->Zb[k][NX] + ws->Vb[k] - ws->ref.u);
            ws->qp.q[k][NX] = gu;
            ws->qp.r[k] = gu;
        } else {
            ws->qp.q[k][NX] = 0.0;
        }
    }
}

/* The stage Hessians of the Gauss-Newton cost, 2 blkdiag(Q, R) in z = (x, u_prev), v. */
static void set_stage_hessians(pdb_nmpc_ws_t *ws)
{
    int k, i, j;
    for (k = 0; k < PDB_NMPC_N; ++k) {
        memset(ws->qp.Q[k], 0, sizeof ws->qp.Q[k]);
        for (i = 0; i < NX; ++i)
            for (j = 0; j < NX; ++j) ws->qp.Q[k][i * NZ + j] = 2.0 * ws->Qw[i * NX + j];
        ws->qp.Q[k][NX * NZ + NX] = 2.0 * ws->Rw;
        memset(ws->qp.S[k], 0, sizeof ws->qp.S[k]);
        ws->qp.S[k][NX] = 2.0 * ws->Rw;
        ws->qp.R[k] = 2.0 * ws->Rw;
    }
}

static void set_terminal_hessian(pdb_nmpc_ws_t *ws)
{
    int i, j;
    memset(ws->qp.Q[PDB_NMPC_N], 0, sizeof ws->qp.Q[PDB_NMPC_N]);
    for (i = 0; i < NX; ++i)
        for (j = 0; j < NX; ++j) ws->qp.Q[PDB_NMPC_N][i * NZ + j] = 2.0 * ws->P[i * NX + j];
}

pdb_nmpc_status_t pdb_nmpc_init(pdb_nmpc_ws_t *ws)
{
    int k;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    if (ws == NULL) return PDB_NMPC_ERR_ARG;
    /* the generated map's own work sizes within the workspace's (rendered at generation) */
    if (pdb_nmpc_F_jac_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0 ||
        sz_arg > PDB_NMPC_CASADI_SZ_ARG || sz_res > PDB_NMPC_CASADI_SZ_RES ||
        sz_iw > PDB_NMPC_CASADI_SZ_IW || sz_w > PDB_NMPC_CASADI_SZ_W)
        return PDB_NMPC_ERR_ARG;
    memset(ws, 0, sizeof *ws);
    ws->qp.N = PDB_NMPC_N;
    for (k = 0; k <= PDB_NMPC_N; ++k) {
        if (k < PDB_NMPC_N) {
            /* A_k's last row: u_k = z[4] + v carried on */
            memset(ws->qp.A[k], 0, sizeof ws->qp.A[k]);
            ws->qp.A[k][NX * NZ + NX] = 1.0;
            ws->qp.B[k][NX] = 1.0;
        }
        ws->qp.m[k] = stage_rows(k, ws->qp.Gz[k], ws->qp.Gv[k]);
    }
    memcpy(ws->Qw, pdb_nmpc_Q, sizeof ws->Qw);
    ws->Rw = PDB_NMPC_R;
    set_stage_hessians(ws);
    memcpy(ws->P, pdb_nmpc_P, sizeof ws->P);
    set_terminal_hessian(ws);
    memcpy(ws->ref.x, pdb_nmpc_x_ref, sizeof ws->ref.x);
    ws->ref.u = PDB_NMPC_U_REF;
    ws->prepared = 0;
    ws->need_last = 0;
    ws->have_guess = 0;
    ws->feedback_kind = PDB_NMPC_FEEDBACK;
    ws->advanced = 0;
    ws->predict = 0;
    return PDB_NMPC_OK;
}

pdb_nmpc_status_t pdb_nmpc_set_feedback(pdb_nmpc_ws_t *ws, int kind)
{
    if (ws == NULL || (kind != PDB_NMPC_FEEDBACK_QP && kind != PDB_NMPC_FEEDBACK_TANGENT))
        return PDB_NMPC_ERR_ARG;
    ws->feedback_kind = kind;
    ws->advanced = 0;
    ws->predict = 0;
    return PDB_NMPC_OK;
}

pdb_nmpc_status_t pdb_nmpc_set_terminal(pdb_nmpc_ws_t *ws, const double P[NX * NX])
{
    if (ws == NULL || P == NULL || !all_finite(P, NX * NX)) return PDB_NMPC_ERR_ARG;
    if (memcmp(P, ws->P, sizeof ws->P) == 0) return PDB_NMPC_OK;   /* the same QP: kept as prepared */
    memcpy(ws->P, P, sizeof ws->P);
    set_terminal_hessian(ws);
    ws->advanced = 0;   /* another QP: the tangent's solved again at the next feedback */
    if (ws->have_guess) gradients(ws);
    return PDB_NMPC_OK;
}

/* 1 if the symmetric 4 x 4 Q is positive semi-definite to rounding: the Cholesky factor of
 * Q + d I exists, d = 1e-12 (1 + max |Q_ij|) (the configuration's own tolerance). */
static int semidefinite(const double Q[NX * NX])
{
    double L[NX][NX], d = 0.0;
    int i, j, k;
    for (i = 0; i < NX * NX; ++i) d = fabs(Q[i]) > d ? fabs(Q[i]) : d;
    d = 1e-12 * (1.0 + d);
    for (j = 0; j < NX; ++j) {
        double s = Q[j * NX + j] + d;
        for (k = 0; k < j; ++k) s -= L[j][k] * L[j][k];
        if (!(s > 0.0)) return 0;
        L[j][j] = sqrt(s);
        for (i = j + 1; i < NX; ++i) {
            double t = Q[i * NX + j];
            for (k = 0; k < j; ++k) t -= L[i][k] * L[j][k];
            L[i][j] = t / L[j][j];
        }
    }
    return 1;
}

pdb_nmpc_status_t pdb_nmpc_set_weights(pdb_nmpc_ws_t *ws, const double Q[NX * NX], double R)
{
    int i, j;
    if (ws == NULL || Q == NULL || !all_finite(Q, NX * NX) || !isfinite(R) || R <= 0.0)
        return PDB_NMPC_ERR_ARG;
    for (i = 0; i < NX; ++i) {
        if (Q[i * NX + i] < 0.0) return PDB_NMPC_ERR_ARG;
        for (j = 0; j < i; ++j)
            if (Q[i * NX + j] != Q[j * NX + i]) return PDB_NMPC_ERR_ARG;
    }
    if (!semidefinite(Q)) return PDB_NMPC_ERR_ARG;   /* an indefinite Q: a non-convex QP */
    memcpy(ws->Qw, Q, sizeof ws->Qw);
    ws->Rw = R;
    set_stage_hessians(ws);
    ws->advanced = 0;
    ws->work.analysed = 0;   /* the stages' constant data changed: the next QP analysed anew */
    if (ws->have_guess) gradients(ws);
    return PDB_NMPC_OK;
}

pdb_nmpc_status_t pdb_nmpc_reset(pdb_nmpc_ws_t *ws, const double x[NX], double u_prev,
                                 const pdb_nmpc_ref_t *ref)
{
    int k, i;
    if (ws == NULL || x == NULL || !all_finite(x, NX) || !isfinite(u_prev) ||
        u_prev < PDB_NMPC_U_MIN || u_prev > PDB_NMPC_U_MAX)
        return PDB_NMPC_ERR_ARG;
    if (ref != NULL) {
        if (!all_finite(ref->x, NX) || !isfinite(ref->u)) return PDB_NMPC_ERR_ARG;
        ws->ref = *ref;
    }
    for (k = 0; k <= PDB_NMPC_N; ++k) {
        for (i = 0; i < NX; ++i) ws->Zb[k][i] = x[i];
        ws->Zb[k][NX] = u_prev;
        if (k < PDB_NMPC_N) ws->Vb[k] = 0.0;
    }
    ws->u_prev = u_prev;
    ws->need_last = 0;
    ws->predict = 0;
    ws->have_guess = 1;
    return pdb_nmpc_prepare(ws);
}

/* The tangent's QP solution for the predicted z_0 (dz_0 = 0). */
static void advance(pdb_nmpc_ws_t *ws)
{
    static const double zero[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    (void)pdb_ocp_qp_resolve(&ws->qp, zero, PDB_NMPC_QP_TOL, PDB_NMPC_QP_RES_TOL, PDB_NMPC_QP_MAX_ITER,
                             &ws->work, &ws->sol);
    ws->advanced = 1;
}

/* The QP of one Gauss-Newton step at the current guess: the shooting map linearized at
 * every stage, the defects, the rows' sides and the gradients. */
static void linearize(pdb_nmpc_ws_t *ws)
{
    double xn[NX], J[NX * NZ];
    int k, i;
    ws->cs_res[0] = xn;
    ws->cs_res[1] = J;
    for (k = 0; k < PDB_NMPC_N; ++k) {
        pdb_ocp_qp_t *qp = &ws->qp;
        const double uk = ws->Zb[k][NX] + ws->Vb[k];
        ws->cs_arg[0] = ws->Zb[k];
        ws->cs_arg[1] = &uk;
        pdb_nmpc_F_jac(ws->cs_arg, ws->cs_res, ws->cs_iw, ws->cs_w, 0);
        /* A_k = [dF/dx dF/du; 0 1] (the last row set in init), B_k = [dF/du; 1] */
        memcpy(qp->A[k], J, sizeof J);
        for (i = 0; i < NX; ++i) qp->B[k][i] = J[i * NZ + NX];
        if (k == PDB_NMPC_N - 1 && ws->need_last) {   /* the shift's new last node: the torque held */
            for (i = 0; i < NX; ++i) ws->Zb[PDB_NMPC_N][i] = xn[i];
            ws->Zb[PDB_NMPC_N][NX] = uk;
        }
        for (i = 0; i < NX; ++i) qp->b[k][i] = xn[i] - ws->Zb[k + 1][i];
        qp->b[k][NX] = uk - ws->Zb[k + 1][NX];
    }
    for (k = 0; k <= PDB_NMPC_N; ++k) stage_h(ws, k, ws->qp.h[k]);
    gradients(ws);
    ws->need_last = 0;
}

/* The QP's solution added to the guess: a full Gauss-Newton step. */
static void add_step(pdb_nmpc_ws_t *ws)
{
    int k, j;
    for (k = 0; k <= PDB_NMPC_N; ++k)
        for (j = 0; j < NZ; ++j) ws->Zb[k][j] += ws->sol.z[k][j];
    for (k = 0; k < PDB_NMPC_N; ++k) ws->Vb[k] += ws->sol.v[k];
}

pdb_nmpc_status_t pdb_nmpc_prepare(pdb_nmpc_ws_t *ws)
{
    static const double zero[NZ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    int j, it;
    if (ws == NULL || !ws->have_guess) return PDB_NMPC_ERR_ARG;
    if (ws->predict) {   /* tangent: z_0 the model's image of the last measurement, u held */
        double xn[NX], J[NX * NZ];
        const double up = ws->u_prev;
        ws->cs_res[0] = xn;
        ws->cs_res[1] = J;
        ws->cs_arg[0] = ws->z_meas;
        ws->cs_arg[1] = &up;
        pdb_nmpc_F_jac(ws->cs_arg, ws->cs_res, ws->cs_iw, ws->cs_w, 0);
        for (j = 0; j < NX; ++j) ws->Zb[0][j] = xn[j];
        ws->Zb[0][NX] = up;
        ws->predict = 0;
    }
    linearize(ws);
    /* [nmpc] sqp_iterations > 1: full Gauss-Newton steps at this z_0 first (the QP solved
       with dz_0 = 0, its step taken, the model linearized again), so the QP left for the
       feedback is the last of PDB_NMPC_SQP_ITERATIONS; a QP that fails ends them there */
    ws->sqp_steps = 1;
    ws->advanced = 0;
    for (it = 1; it < PDB_NMPC_SQP_ITERATIONS; ++it) {
        (void)pdb_ocp_qp_resolve(&ws->qp, zero, PDB_NMPC_QP_TOL, PDB_NMPC_QP_RES_TOL,
                                 PDB_NMPC_QP_MAX_ITER, &ws->work, &ws->sol);
        if ((ws->sol.status != PDB_OCP_QP_SOLVED && ws->sol.status != PDB_OCP_QP_MAXITER) ||
            !all_finite(ws->sol.v, PDB_NMPC_N) || !all_finite(&ws->sol.z[0][0], (PDB_NMPC_N + 1) * NZ)) {
            ws->advanced = 1;   /* sol is this QP's for dz_0 = 0: the tangent's, not solved again */
            break;
        }
        add_step(ws);
        linearize(ws);
        ws->sqp_steps = it + 1;
    }
    ws->prepared = 1;
    if (ws->feedback_kind != PDB_NMPC_FEEDBACK_TANGENT) ws->advanced = 0;
    else if (!ws->advanced) advance(ws);
    return PDB_NMPC_OK;
}

int pdb_nmpc_sqp_steps(const pdb_nmpc_ws_t *ws) { return ws ? ws->sqp_steps : 0; }

/* The tangent's first-order change for dz0 (pdb_nmpc.c's head) into ws->tz, ws->tv; 1 if the
 * advanced solution plus it keeps every row within 1e-6 (1 + |h|), 0 if it leaves one (the
 * active set changed: the QP is then solved for dz0). */
static int tangent_step(pdb_nmpc_ws_t *ws, const double dz0[NZ])
{
    const pdb_ocp_qp_t *qp = &ws->qp;
    int k, i, j, fits = 1;
    memcpy(ws->tz[0], dz0, sizeof ws->tz[0]);
    for (k = 0; k <= PDB_NMPC_N; ++k) {
        const double *d = ws->tz[k];
        double e = 0.0;
        if (k < PDB_NMPC_N) {
            const double *A = qp->A[k], *B = qp->B[k], *K = ws->work.K[k];
            for (j = 0; j < NZ; ++j) e += K[j] * d[j];
            ws->tv[k] = e;
            for (i = 0; i < NZ; ++i) {
                double s = B[i] * e;
                for (j = 0; j < NZ; ++j) s += A[i * NZ + j] * d[j];
                ws->tz[k + 1][i] = s;
            }
        }
        for (i = 0; i < qp->m[k]; ++i) {
            double r = (k < PDB_NMPC_N) ? qp->Gv[k][i] * (ws->sol.v[k] + e) : 0.0;
            for (j = 0; j < NZ; ++j) r += qp->Gz[k][i * NZ + j] * (ws->sol.z[k][j] + d[j]);
            if (r - qp->h[k][i] > 1e-6 * (1.0 + fabs(qp->h[k][i]))) fits = 0;
        }
    }
    return fits;
}

/* The advanced solution plus the tangent's change, added to the guess. */
static void apply_tangent(pdb_nmpc_ws_t *ws)
{
    int k, j;
    for (k = 0; k <= PDB_NMPC_N; ++k) {
        for (j = 0; j < NZ; ++j) ws->Zb[k][j] += ws->sol.z[k][j] + ws->tz[k][j];
        if (k < PDB_NMPC_N) ws->Vb[k] += ws->sol.v[k] + ws->tv[k];
    }
}

static void shift(pdb_nmpc_ws_t *ws)
{
    memmove(ws->Zb[0], ws->Zb[1], PDB_NMPC_N * sizeof ws->Zb[0]);
    memmove(ws->Vb, ws->Vb + 1, (PDB_NMPC_N - 1) * sizeof ws->Vb[0]);
    ws->Vb[PDB_NMPC_N - 1] = 0.0;
    ws->need_last = 1;
    ws->prepared = 0;
    ws->advanced = 0;
}

pdb_nmpc_status_t pdb_nmpc_feedback(pdb_nmpc_ws_t *ws, const double x_meas[NX],
                                    const pdb_nmpc_ref_t *ref, double *u, pdb_nmpc_info_t *info)
{
    pdb_nmpc_status_t status = PDB_NMPC_OK;
    double z0[NZ], dz0[NZ], uo;
    const double up = ws ? ws->u_prev : 0.0;
    int j, accept = 0, tangent = 0;
    if (info) {
        info->status = PDB_NMPC_ERR_ARG;
        info->qp_status = -1;
        info->qp_iterations = 0;
    }
    if (ws == NULL || u == NULL || !ws->prepared) return PDB_NMPC_ERR_ARG;
    if (x_meas == NULL || !all_finite(x_meas, NX) ||
        (ref != NULL && (!all_finite(ref->x, NX) || !isfinite(ref->u)))) {
        status = PDB_NMPC_ERR_NONFINITE;
        ws->predict = 0;   /* nothing measured to predict from: z_0 stays the plan's */
    } else {
        if (ref != NULL && (memcmp(ref->x, ws->ref.x, sizeof ws->ref.x) != 0 || ref->u != ws->ref.u)) {
            ws->ref = *ref;
            gradients(ws);
            ws->advanced = 0;
        }
        for (j = 0; j < NX; ++j) z0[j] = x_meas[j];
        z0[NX] = up;
        for (j = 0; j < NZ; ++j) dz0[j] = z0[j] - ws->Zb[0][j];
        if (ws->feedback_kind == PDB_NMPC_FEEDBACK_TANGENT) {
            if (!ws->advanced) advance(ws);
            if (ws->sol.status != PDB_OCP_QP_SOLVED && ws->sol.status != PDB_OCP_QP_MAXITER) {
                tangent = 1;   /* the QP failed at the prediction: its status and the fallback */
            } else {
                /* the gains are the last factorization's: a QP solved without one, or a step
                   that leaves a row, is solved for dz0 */
                tangent = ws->sol.iterations > 0 && all_finite(ws->sol.v, PDB_NMPC_N) &&
                          tangent_step(ws, dz0);
            }
        }
        if (!tangent)
            pdb_ocp_qp_resolve(&ws->qp, dz0, PDB_NMPC_QP_TOL, PDB_NMPC_QP_RES_TOL, PDB_NMPC_QP_MAX_ITER,
                               &ws->work, &ws->sol);
        if (info) {
            info->qp_status = ws->sol.status;
            info->qp_iterations = ws->sol.iterations;
        }
        switch (ws->sol.status) {
        case PDB_OCP_QP_SOLVED: status = PDB_NMPC_OK; accept = 1; break;
        case PDB_OCP_QP_MAXITER: status = PDB_NMPC_QP_MAXITER; accept = 1; break;
        case PDB_OCP_QP_NUMERICAL: status = PDB_NMPC_QP_NUMERICAL; break;
        case PDB_OCP_QP_DIVERGED: status = PDB_NMPC_QP_INFEASIBLE; break;
        default: status = PDB_NMPC_QP_BADARG; break;
        }
        if (accept && !all_finite(ws->sol.v, PDB_NMPC_N)) {
            accept = 0;
            status = PDB_NMPC_QP_NUMERICAL;
        }
        if (accept && tangent) {
            apply_tangent(ws);
        } else if (accept) {
            add_step(ws);
        }
        for (j = 0; j < NZ; ++j) ws->Zb[0][j] = z0[j];
        if (ws->feedback_kind == PDB_NMPC_FEEDBACK_TANGENT) {
            memcpy(ws->z_meas, z0, sizeof ws->z_meas);
            ws->predict = 1;
        }
    }
    if (accept && !tangent) {
        uo = up + ws->Vb[0];
    } else {   /* the previous plan's torque, or the tangent's (first order in dz0, so the
                  QP's rate bounds are not kept by it): within the rate bounds */
        uo = clip(up + ws->Vb[0], up + PDB_NMPC_DU_MIN, up + PDB_NMPC_DU_MAX);
    }
    if (!isfinite(uo)) uo = up;
    uo = clip(uo, PDB_NMPC_U_MIN, PDB_NMPC_U_MAX);
    ws->u_prev = uo;
    *u = uo;
    shift(ws);
    if (info) info->status = status;
    return status;
}

pdb_nmpc_status_t pdb_nmpc_step(pdb_nmpc_ws_t *ws, const double x_meas[NX],
                                const pdb_nmpc_ref_t *ref, double *u, pdb_nmpc_info_t *info)
{
    const pdb_nmpc_status_t s = pdb_nmpc_feedback(ws, x_meas, ref, u, info);
    if (s != PDB_NMPC_ERR_ARG) pdb_nmpc_prepare(ws);
    return s;
}
