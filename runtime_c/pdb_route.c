/*
 * pdb_route.c: the route supervisor (pdb_route.h), sample for sample the arithmetic of
 * python/pendubot/nmpc/route_controller.py (RouteController._control, lmpc_until
 * "leg_end" and "brake") and nmpc/route.py (Sequencer, HoldSwitch, nearest_turn, wrapped_error), so
 * that the two give the same torques (tests/test_route_c.py).
 */
#include "pdb_route.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#define TWO_PI 6.283185307179586

/* The route's estimator: the NMPC's own ([nmpc.estimator]: pdb_route_est.c, the EKF on its
 * data) or the linear MPC folder's pdb_estimator.c itself (any kind, the MHE too) */
#if PDB_ROUTE_EST_OWN
#define ROUTE_EST(f) pdb_route_est_##f
#else
#define ROUTE_EST(f) pdb_est_##f
#endif

/* Python's float %: the remainder with the divisor's sign. */
static double pymod(double a, double m)
{
    double r = fmod(a, m);
    if (r != 0.0 && (r < 0.0) != (m < 0.0)) r += m;
    return r;
}

/* Python's round() of a float to a whole number: half to even (nearbyint in the default
 * rounding mode, FE_TONEAREST, which nothing here changes). */
static double pyround(double a) { return nearbyint(a); }

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static int all_finite(const double x[4])
{
    return isfinite(x[0]) && isfinite(x[1]) && isfinite(x[2]) && isfinite(x[3]);
}

/* route.nearest_turn: r's two angles moved by whole turns to the nearest of x's. */
static void nearest_turn(const double x[4], const double r0[4], double r[4])
{
    int i;
    memcpy(r, r0, 4 * sizeof r[0]);
    for (i = 0; i < 4; i += 2) r[i] += 2.0 * 3.141592653589793 * pyround((x[i] - r[i]) / TWO_PI);
}

/* route.wrapped_error: x - r, the angles' differences wrapped into [-pi, pi). */
static void wrapped_error(const double x[4], const double r[4], double e[4])
{
    int i;
    for (i = 0; i < 4; ++i) e[i] = x[i] - r[i];
    for (i = 0; i < 4; i += 2) e[i] = pymod(e[i] + 3.141592653589793, TWO_PI) - 3.141592653589793;
}

static int within(const pdb_route_t *r, const double x[4], const double ref[4])
{
    double e[4];
    wrapped_error(x, ref, e);
    return fabs(e[0]) < r->spec.tol_angle && fabs(e[2]) < r->spec.tol_angle &&
           fabs(e[1]) < r->spec.tol_rate && fabs(e[3]) < r->spec.tol_rate;
}

static int range_ok(double v, double lo, double hi) { return isfinite(v) && v >= lo && v <= hi; }

/* -- the leg logic (Sequencer) --------------------------------------------------------- */

static pdb_route_leg_t *leg_now(pdb_route_t *r) { return &r->legs[r->n_started - 1]; }

static void start_leg(pdb_route_t *r, int li, int64_t k, const double x[4])
{
    pdb_route_leg_t *lg = &r->legs[li];
    const int eq = r->spec.legs[li + 1];
    lg->target = eq;
    nearest_turn(x, PDB_ROUTE_EQ_X[eq], lg->ref_x);
    lg->ref_u = PDB_ROUTE_EQ_U[eq];
    lg->k_start = k;
    lg->k_reached = lg->k_end = -1;
    r->n_started = li + 1;
    r->inside = 0;
    ++r->ref_version;
}

/* Sequencer.recentre: 1 when the leg's reference moved by whole turns to the state's. */
static int recentre(pdb_route_t *r, const double x[4])
{
    pdb_route_leg_t *lg = leg_now(r);
    double moved[4];
    if (!(fabs(x[0] - lg->ref_x[0]) > PDB_ROUTE_RECENTRE * 2.0 * 3.141592653589793 ||
          fabs(x[2] - lg->ref_x[2]) > PDB_ROUTE_RECENTRE * 2.0 * 3.141592653589793))
        return 0;
    nearest_turn(x, lg->ref_x, moved);
    memcpy(lg->ref_x, moved, sizeof moved);
    ++r->recentred;
    ++r->ref_version;
    return 1;
}

/* Sequencer.observe (x finite). */
static void observe(pdb_route_t *r, int64_t k, const double x[4])
{
    pdb_route_leg_t *lg;
    if (r->state != PDB_ROUTE_RUNNING) return;
    if (r->n_started == 0) start_leg(r, 0, k, x);
    lg = leg_now(r);
    if (lg->k_end >= 0 && k >= lg->k_end) {
        if (r->n_started >= r->spec.n_legs) {
            r->state = PDB_ROUTE_COMPLETE;
            return;
        }
        start_leg(r, r->n_started, k, x);
        lg = leg_now(r);
    }
    r->inside = within(r, x, lg->ref_x) ? r->inside + 1 : 0;
    if (lg->k_reached < 0) {
        if (r->inside >= r->settle_n) {
            const int64_t dw = (int64_t)pyround(r->spec.dwell[r->n_started - 1] / PDB_ROUTE_T);
            lg->k_reached = k - r->settle_n + 1;
            lg->k_end = lg->k_reached + (r->settle_n > dw ? r->settle_n : dw);
        } else if (k - lg->k_start >= r->timeout_n) {
            r->state = PDB_ROUTE_TIMEOUT;
            lg->k_end = k;
        }
    }
}

/* -- the NMPC's weights and terminal weight (CRti, HoldSwitch) ------------------------- */

static int set_terminal(pdb_route_t *r)
{
    const int eq = leg_now(r)->target;
    const double *P = r->weights == 1 ? PDB_ROUTE_P_HOLD[eq]
                    : r->weights == 2 ? PDB_ROUTE_P_LOST[eq] : PDB_ROUTE_P_TRANSFER[eq];
    r->term_version = r->ref_version;
    return pdb_nmpc_set_terminal(&r->nmpc, P) == PDB_NMPC_OK ? 0 : -1;
}

/* which: 0 the transfer's (the OCP's), 1 the hold's, 2 the lost (CRti.set_weights) */
static int set_weights(pdb_route_t *r, int which)
{
    const int st = which == 1 ? pdb_nmpc_set_weights(&r->nmpc, PDB_ROUTE_Q_HOLD, PDB_ROUTE_R_HOLD)
                 : which == 2 ? pdb_nmpc_set_weights(&r->nmpc, PDB_ROUTE_Q_LOST, PDB_ROUTE_R_LOST)
                 : pdb_nmpc_set_weights(&r->nmpc, PDB_ROUTE_Q_TRANSFER, PDB_ROUTE_R_TRANSFER);
    if (st != PDB_NMPC_OK) return -1;
    r->weights = which;
    return set_terminal(r);
}

/* HoldSwitch.update: the hold weights from the first sample the leg's equilibrium is
 * within the tolerances until the next leg starts (the switch counted once made). */
static int update_weights(pdb_route_t *r)
{
    int inside;
    if (!PDB_ROUTE_HOLD || r->n_started == 0) return 0;
    inside = r->inside > 0 || leg_now(r)->k_reached >= 0;
    if (r->hold_leg != r->n_started - 1 && inside) {
        if (set_weights(r, 1) != 0) return -1;
        r->hold_leg = r->n_started - 1;
        ++r->hold_switches;
    } else if (r->hold_leg >= 0 && r->hold_leg != r->n_started - 1) {
        if (set_weights(r, 0) != 0) return -1;
        r->hold_leg = -1;
        ++r->hold_switches;
    }
    return 0;
}

/* -- the controller (RouteController) ------------------------------------------------- */

/* The torque within its bounds and the rate bounds about the torque applied last. */
static double within_bounds(const pdb_route_t *r, double u)
{
    return clamp(clamp(u, r->u + PDB_ROUTE_DU_MIN, r->u + PDB_ROUTE_DU_MAX), PDB_ROUTE_U_MIN,
                 PDB_ROUTE_U_MAX);
}

static void put(pdb_route_out_t *out, const pdb_route_t *r, int source, int status, int iterations)
{
    out->u = r->u;
    out->leg = r->n_started - 1;
    out->source = source;
    out->status = status;
    out->iterations = iterations;
}

static void no_state(pdb_route_t *r, pdb_route_out_t *out)
{
    ++r->no_state;
    r->u = r->u_nmpc = within_bounds(r, 0.0);
    r->fresh = 1;
    put(out, r, PDB_ROUTE_SRC_NO_STATE, PDB_ROUTE_STATUS_NO_STATE, 0);
}

static int on_lmpc_leg(const pdb_route_t *r)
{
    if (PDB_ROUTE_LMPC_TARGET < 0 || r->n_started == 0 || r->lmpc_done) return 0;
    if (r->spec.lmpc_until_brake) return 1;   /* the regulator's one leg (pdb_route_set checks it) */
    return r->spec.legs[r->n_started - 1] == PDB_ROUTE_LMPC_START &&
           r->legs[r->n_started - 1].target == PDB_ROUTE_LMPC_TARGET;
}

/* The largest |rate| of the guess's nodes; NaN if any is (as numpy's max: no restart then). */
static double guess_rate_max(const pdb_route_t *r)
{
    const double *z = pdb_nmpc_guess_z(&r->nmpc);
    double m = 0.0;
    int k, j;
    for (k = 0; k <= PDB_NMPC_N; ++k)
        for (j = 1; j <= 3; j += 2) {
            const double a = fabs(z[PDB_NMPC_NZ * k + j]);
            if (isnan(a)) return a;
            if (a > m) m = a;
        }
    return m;
}

/* q: the angles of pdb_route_step_angles (the regulator's linear MPC flies its own angle step
 * on them), NULL from pdb_route_step */
static pdb_route_status_t control(pdb_route_t *r, const double x[4], const double *q,
                                  pdb_route_out_t *out)
{
    const int64_t k = r->k++;
    const int finite = all_finite(x);
    pdb_nmpc_ref_t ref;
    double e[4], u = NAN;
    int st;
    if (!finite && !r->lmpc_on) {
        no_state(r, out);
        return PDB_ROUTE_OK;
    }
    if (finite) observe(r, k, x);
    /* (the regulator's linear MPC holds on past the one leg's dwell: only its brake ends it) */
    if ((r->spec.lmpc_until_brake || r->state == PDB_ROUTE_RUNNING) && on_lmpc_leg(r)) {
        pdb_info_t info;
        double ul;
        if (!r->lmpc_on) {   /* bumpless: its rate limit from the torque applied last */
            pdb_reset(&r->lmpc);
            if (pdb_set_history(&r->lmpc, 0, clamp(r->u, PDB_ROUTE_U_MIN, PDB_ROUTE_U_MAX), 0.0) != PDB_OK)
                goto refused;   /* (only the torque is checked: the NMPC's bounds hold it) */
            r->lmpc_on = 1;
        }
        if (r->spec.lmpc_until_brake && q != NULL) pdb_step_angles(&r->lmpc, q, &ul, &info);
        else pdb_step(&r->lmpc, x, &ul, &info);
        if (!(r->spec.lmpc_until_brake && info.mode == PDB_MODE_BRAKE)) {
            ++r->lmpc_samples;
            r->u = r->u_nmpc = ul;
            put(out, r, PDB_ROUTE_SRC_LMPC, info.status, info.iterations);
            return PDB_ROUTE_OK;
        }
        r->lmpc_done = 1;   /* its brake's torque not applied: the NMPC from this sample */
        r->lost_due = PDB_ROUTE_LOST && r->lmpc_samples > 0;
    }
    if (r->lmpc_on) {   /* its leg ended: the NMPC from here, cold */
        r->lmpc_on = 0;
        r->fresh = 1;
    }
    if (!finite) {
        no_state(r, out);
        return PDB_ROUTE_OK;
    }
    if (PDB_ROUTE_SPIN_RATE > 0.0 && (fabs(x[1]) > PDB_ROUTE_SPIN_RATE || fabs(x[3]) > PDB_ROUTE_SPIN_RATE)) {
        ++r->spins;
        r->u = r->u_nmpc = within_bounds(r, -PDB_ROUTE_SPIN_KD * x[1]);
        r->fresh = 1;
        put(out, r, PDB_ROUTE_SRC_SPIN, PDB_ROUTE_STATUS_SPIN, 0);
        return PDB_ROUTE_OK;
    }
    if ((k - r->k0) % PDB_ROUTE_EVERY != 0 && !r->fresh) {   /* the torque held between */
        put(out, r, PDB_ROUTE_SRC_HELD, PDB_NMPC_OK, 0);
        return PDB_ROUTE_OK;
    }
    if (recentre(r, x)) r->fresh = 1;
    if (update_weights(r) != 0) goto refused;
    if (r->nmpc_fails >= PDB_ROUTE_RESTART_AFTER ||
        (r->spec.restart_bad_guess && r->nmpc_fails && r->nmpc_status == PDB_NMPC_QP_BADARG)) {
        r->fresh = 1;
        ++r->restarts;
    }
    memcpy(ref.x, leg_now(r)->ref_x, sizeof ref.x);
    ref.u = leg_now(r)->ref_u;
    if (r->fresh) {
        r->u_nmpc = clamp(r->u_nmpc, PDB_ROUTE_U_MIN, PDB_ROUTE_U_MAX);
        if (pdb_nmpc_reset(&r->nmpc, x, r->u_nmpc, &ref) != PDB_NMPC_OK || set_terminal(r) != 0)
            goto refused;
        r->nmpc_fails = 0;
        r->nmpc_status = PDB_NMPC_OK;
        r->fresh = 0;
        r->k0 = k;
        if (r->lost_due) {   /* (kept through later cold starts until the reset) */
            if (set_weights(r, 2) != 0) goto refused;
            r->lost_due = 0;
            r->lost_on = 1;
            ++r->lost_takeovers;
        }
    }
    if (r->term_version != r->ref_version && set_terminal(r) != 0) goto refused;
    st = pdb_nmpc_step(&r->nmpc, x, &ref, &u, NULL);
    r->nmpc_status = st;
    r->nmpc_fails = (st == PDB_NMPC_OK || st == PDB_NMPC_QP_MAXITER) ? 0 : r->nmpc_fails + 1;
    if (r->nmpc_fails) {
        ++r->qp_failures;
    } else if (PDB_ROUTE_GUESS_RATE > 0.0 && guess_rate_max(r) > PDB_ROUTE_GUESS_RATE) {
        ++r->diverged_guesses;
        ++r->restarts;
        r->fresh = 1;
    }
    if (isfinite(u)) {
        double d = 0.0;
        r->u_nmpc = u;
        wrapped_error(x, ref.x, e);
        if ((fabs(e[0]) > fabs(e[2]) ? fabs(e[0]) : fabs(e[2])) < PDB_ROUTE_DISTURBANCE)
            d = clamp(r->d_f, -PDB_ROUTE_D_MAX, PDB_ROUTE_D_MAX);
        r->u = within_bounds(r, r->u_nmpc - d);
    }
    put(out, r, PDB_ROUTE_SRC_NMPC, st, 0);
    return PDB_ROUTE_OK;
refused:
    no_state(r, out);
    return PDB_ROUTE_ERR_REFUSED;
}

/* -- the calls ------------------------------------------------------------------------ */

pdb_route_status_t pdb_route_init(pdb_route_t *r)
{
    int i;
    if (r == NULL) return PDB_ROUTE_ERR_ARG;
    memset(r, 0, sizeof *r);
    for (i = 0; i < 4; ++i) r->x_hat[i] = NAN;
    if (pdb_init(&r->lmpc) != PDB_OK || pdb_nmpc_init(&r->nmpc) != PDB_NMPC_OK)
        return PDB_ROUTE_ERR_INIT;
    ROUTE_EST(reset)(&r->est);
    r->hold_leg = -1;
    r->initialized = 1;
    return PDB_ROUTE_OK;
}

pdb_route_status_t pdb_route_set(pdb_route_t *r, const pdb_route_spec_t *s)
{
    int i;
    if (r == NULL || s == NULL) return PDB_ROUTE_ERR_ARG;
    if (!r->initialized) return PDB_ROUTE_ERR_INIT;
    if (s->n_legs < 1 || s->n_legs > PDB_ROUTE_LEGS_MAX) return PDB_ROUTE_ERR_ARG;
    for (i = 0; i <= s->n_legs; ++i) {
        if (s->legs[i] < 0 || s->legs[i] >= PDB_ROUTE_N_EQ) return PDB_ROUTE_ERR_ARG;
        if (i > 0 && s->n_legs > 1 && s->legs[i] == s->legs[i - 1]) return PDB_ROUTE_ERR_ARG;
    }
    for (i = 0; i < s->n_legs; ++i)
        if (!range_ok(s->dwell[i], 0.0, 600.0)) return PDB_ROUTE_ERR_ARG;
    if (!range_ok(s->settle, 0.0, 60.0) || !range_ok(s->tol_angle, 1e-6, 3.141592653589793) ||
        !range_ok(s->tol_rate, 1e-6, 100.0) || !range_ok(s->leg_timeout, 0.01, 3600.0) ||
        !(PDB_ROUTE_MARGIN * s->tol_angle >= 1e-6) || !(PDB_ROUTE_MARGIN * s->tol_rate >= 1e-6) ||
        (s->restart_bad_guess != 0 && s->restart_bad_guess != 1) ||
        (s->lmpc_until_brake != 0 && s->lmpc_until_brake != 1))
        return PDB_ROUTE_ERR_ARG;
    if (s->lmpc_until_brake && (PDB_ROUTE_LMPC_TARGET < 0 || s->n_legs != 1 ||
                                s->legs[0] != PDB_ROUTE_LMPC_TARGET || s->legs[1] != PDB_ROUTE_LMPC_TARGET))
        return PDB_ROUTE_ERR_ARG;   /* the regulator at the linear MPC's equilibrium only */
    r->next = *s;
    r->have_spec = 1;
    return PDB_ROUTE_OK;
}

pdb_route_status_t pdb_route_reset(pdb_route_t *r)
{
    int i;
    if (r == NULL) return PDB_ROUTE_ERR_ARG;
    if (!r->initialized || !r->have_spec) return PDB_ROUTE_ERR_INIT;
    r->spec = r->next;
    r->spec.tol_angle = PDB_ROUTE_MARGIN * r->next.tol_angle;
    r->spec.tol_rate = PDB_ROUTE_MARGIN * r->next.tol_rate;
    r->settle_n = (int64_t)pyround(r->next.settle / PDB_ROUTE_T);
    if (r->settle_n < 1) r->settle_n = 1;
    r->timeout_n = (int64_t)pyround(r->next.leg_timeout / PDB_ROUTE_T);
    r->state = PDB_ROUTE_RUNNING;
    r->n_started = 0;
    r->inside = 0;
    r->recentred = 0;
    r->u = r->u_nmpc = r->d_f = 0.0;
    r->k = r->k0 = 0;
    r->fresh = 1;
    r->lmpc_on = r->lmpc_done = r->lost_due = 0;
    r->restarts = r->qp_failures = r->no_state = r->spins = r->lmpc_samples = 0;
    r->diverged_guesses = r->lost_takeovers = 0;
    r->hold_leg = -1;
    r->hold_switches = 0;
    for (i = 0; i < 4; ++i) r->x_hat[i] = NAN;
    ROUTE_EST(reset)(&r->est);
    r->ready = 1;
    if (r->lost_on) {   /* the OCP's weights back for the next start */
        if (pdb_nmpc_set_weights(&r->nmpc, PDB_ROUTE_Q_TRANSFER, PDB_ROUTE_R_TRANSFER) != PDB_NMPC_OK ||
            pdb_nmpc_set_terminal(&r->nmpc, PDB_ROUTE_P_TRANSFER[r->spec.legs[0]]) != PDB_NMPC_OK)
            return PDB_ROUTE_ERR_REFUSED;
        r->lost_on = 0;
        r->weights = 0;
    }
    /* HoldSwitch.start: the transfer's weights, the terminal weight of the route's start */
    if (PDB_ROUTE_HOLD) {
        const int st = pdb_nmpc_set_weights(&r->nmpc, PDB_ROUTE_Q_TRANSFER, PDB_ROUTE_R_TRANSFER);
        r->weights = 0;
        if (st != PDB_NMPC_OK || pdb_nmpc_set_terminal(&r->nmpc, PDB_ROUTE_P_TRANSFER[r->spec.legs[0]]) != PDB_NMPC_OK)
            return PDB_ROUTE_ERR_REFUSED;
    }
    r->term_version = r->ref_version - 1;   /* not the first leg's: set at its first sample */
    return PDB_ROUTE_OK;
}

pdb_route_status_t pdb_route_set_history(pdb_route_t *r, double u_prev)
{
    if (r == NULL || !isfinite(u_prev)) return PDB_ROUTE_ERR_ARG;
    if (!r->ready) return PDB_ROUTE_ERR_INIT;
    r->u = r->u_nmpc = u_prev;
    return PDB_ROUTE_OK;
}

pdb_route_status_t pdb_route_step_angles(pdb_route_t *r, const double q[2], pdb_route_out_t *out)
{
    double u_prev;
    pdb_route_status_t st;
    if (r == NULL || q == NULL || out == NULL) return PDB_ROUTE_ERR_ARG;
    if (!r->ready) return PDB_ROUTE_ERR_INIT;
    u_prev = r->u;
    ROUTE_EST(measure)(&r->est, q, u_prev, r->x_hat);
#if PDB_EST_N == 5   /* (the route's own has the same state: pdb_route_est.c) */
    if (isfinite(r->est.d)) r->d_f = PDB_ROUTE_D_A * r->d_f + (1.0 - PDB_ROUTE_D_A) * r->est.d;
#endif
    st = control(r, r->x_hat, q, out);
    ROUTE_EST(after_step)(&r->est, out->u, 0, u_prev);
    return st;
}

pdb_route_status_t pdb_route_step(pdb_route_t *r, const double x[4], pdb_route_out_t *out)
{
    if (r == NULL || x == NULL || out == NULL) return PDB_ROUTE_ERR_ARG;
    if (!r->ready) return PDB_ROUTE_ERR_INIT;
    memcpy(r->x_hat, x, sizeof r->x_hat);
    return control(r, r->x_hat, NULL, out);
}

int pdb_route_state(const pdb_route_t *r) { return r == NULL ? -1 : r->state; }
int pdb_route_done(const pdb_route_t *r) { return r != NULL && r->state != PDB_ROUTE_RUNNING; }
const double *pdb_route_estimate(const pdb_route_t *r) { return r == NULL ? NULL : r->x_hat; }
size_t pdb_route_size(void) { return sizeof(pdb_route_t); }
size_t pdb_route_head_size(void) { return offsetof(pdb_route_t, x_hat) + sizeof(double[4]); }
int pdb_route_legs_max(void) { return PDB_ROUTE_LEGS_MAX; }

int pdb_route_head_offsets(size_t *out, int n)
{
#define F(f) offsetof(pdb_route_t, f)
    static const size_t off[] = {
        F(spec), F(next), F(initialized), F(have_spec), F(ready), F(settle_n), F(timeout_n),
        F(state), F(n_started), F(legs), F(inside), F(recentred), F(ref_version), F(hold_leg),
        F(hold_switches), F(weights), F(term_version), F(u), F(u_nmpc), F(d_f), F(k), F(k0),
        F(fresh), F(nmpc_fails), F(nmpc_status), F(lmpc_on), F(lmpc_done), F(lost_due),
        F(lost_on), F(restarts), F(qp_failures), F(no_state), F(spins), F(lmpc_samples),
        F(diverged_guesses), F(lost_takeovers), F(x_hat),
        /* the run's route and a leg, field by field (a field in padding moves no offset above) */
        F(spec.n_legs), F(spec.legs), F(spec.dwell), F(spec.settle), F(spec.tol_angle),
        F(spec.tol_rate), F(spec.leg_timeout), F(spec.restart_bad_guess), F(spec.lmpc_until_brake),
        F(legs[0].target), F(legs[0].ref_x), F(legs[0].ref_u), F(legs[0].k_start),
        F(legs[0].k_reached), F(legs[0].k_end) };
#undef F
    const int count = (int)(sizeof off / sizeof off[0]);
    int i;
    for (i = 0; out != NULL && i < n && i < count; ++i) out[i] = off[i];
    return count;
}

const char *pdb_route_status_str(int status)
{
    switch (status) {
    case PDB_ROUTE_OK: return "ok";
    case PDB_ROUTE_ERR_ARG: return "bad argument (NULL, or a route or value out of range)";
    case PDB_ROUTE_ERR_INIT: return "not ready (pdb_route_init failed, no pdb_route_set before the reset, or no reset before the step)";
    case PDB_ROUTE_ERR_REFUSED: return "a controller refused a start or a weight: the no-state ramp";
    default: return "unknown status";
    }
}
