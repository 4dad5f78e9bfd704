/*
 * pdb_excite.c: the excitation experiment's law (pdb_excite.h), sample by sample.
 * Written to give the same doubles as python/pendubot/ident/excitation.py (Player):
 * the same operations in the same order, no fused multiply-add (ISO C99 mode).
 */
#include "pdb_excite.h"

#include <math.h>
#include <stdio.h>

/* min(max(v, lo), hi) as Python's built-ins evaluate it */
static double clip(double v, double lo, double hi)
{
    if (lo > v) {
        v = lo;
    }
    if (hi < v) {
        v = hi;
    }
    return v;
}

/* the torque bounds, then the rate bounds from u_prev (excitation.limit) */
static double limit(const pdb_exc_data_t *d, double u, double u_prev)
{
    u = clip(u, d->u_min, d->u_max);
    return u_prev + clip(u - u_prev, d->du_min, d->du_max);
}

const char *pdb_exc_status_name(int status)
{
    static const char *const names[] = {"playing", "ended", "q1 - q1_ref left the box",
                                        "dq1 left the box", "dq2 left the box",
                                        "no finite measurement"};
    return status >= 0 && status <= PDB_EXC_STOP_NO_MEAS ? names[status] : "unknown";
}

const char *pdb_exc_check(const pdb_exc_data_t *d, double T, long max_samples, char *why, size_t n)
{
    long k;
    if (d == NULL || d->s == NULL || d->id == NULL || d->kind == NULL) {
        snprintf(why, n, "the excitation data is incomplete (a NULL field)");
        return why;
    }
    if (d->K < 1 || d->K > max_samples - PDB_EXC_RAMP_MAX - 1) {
        snprintf(why, n, "excitation K = %ld: must be 1 to %ld samples", d->K,
                 max_samples - PDB_EXC_RAMP_MAX - 1);
        return why;
    }
    if (!(fabs(d->T - T) <= 1e-12 * T)) {
        snprintf(why, n, "excitation T = %.17g s: not this design's T = %.17g s", d->T, T);
        return why;
    }
    for (k = 0; k < d->K; ++k) {
        if (!isfinite(d->s[k])) {
            snprintf(why, n, "excitation s[%ld] = %g: must be finite", k, d->s[k]);
            return why;
        }
    }
    if (!(isfinite(d->u_min) && isfinite(d->u_max) && d->u_min <= 0.0 && 0.0 <= d->u_max
          && d->u_min < d->u_max)) {
        snprintf(why, n, "excitation torque bounds [%g, %g]: must be finite with 0 inside",
                 d->u_min, d->u_max);
        return why;
    }
    if (!(isfinite(d->du_min) && isfinite(d->du_max) && d->du_min < 0.0 && 0.0 < d->du_max)) {
        snprintf(why, n, "excitation rate bounds [%g, %g]: must be finite, du_min < 0 < du_max",
                 d->du_min, d->du_max);
        return why;
    }
    if (!(isfinite(d->kp) && d->kp >= 0.0 && isfinite(d->kd) && d->kd >= 0.0)) {
        snprintf(why, n, "excitation PD kp = %g, kd = %g: must be finite and >= 0", d->kp, d->kd);
        return why;
    }
    if (!(isfinite(d->q1_ref) && isfinite(d->box_q1) && d->box_q1 > 0.0 && isfinite(d->box_dq1)
          && d->box_dq1 > 0.0 && isfinite(d->box_dq2) && d->box_dq2 > 0.0)) {
        snprintf(why, n, "excitation box q1_ref = %g, box_q1 = %g, box_dq1 = %g, box_dq2 = %g: "
                 "the centre finite, the half-widths finite and > 0",
                 d->q1_ref, d->box_q1, d->box_dq1, d->box_dq2);
        return why;
    }
    return NULL;
}

void pdb_exc_init(pdb_exc_t *e, const pdb_exc_data_t *d)
{
    e->d = d;
    e->k = 0;
    e->k_end = -1;
    e->u_prev = 0.0;
    e->q_prev[0] = e->q_prev[1] = 0.0;
    e->status = PDB_EXC_PLAYING;
    e->stop_value = 0.0;
}

static void stop(pdb_exc_t *e, int status, double value)
{
    e->status = status;
    e->k_end = e->k;
    e->stop_value = value;
}

int pdb_exc_step(pdb_exc_t *e, const double q[2], double *u)
{
    const pdb_exc_data_t *d = e->d;
    double dq1 = 0.0, dq2 = 0.0, v;
    if (e->status == PDB_EXC_PLAYING) {
        if (!(isfinite(q[0]) && isfinite(q[1]))) {
            stop(e, PDB_EXC_STOP_NO_MEAS, NAN);
        } else {
            if (e->k > 0) {
                dq1 = (q[0] - e->q_prev[0]) / d->T;
                dq2 = (q[1] - e->q_prev[1]) / d->T;
            }
            v = q[0] - d->q1_ref;
            if (fabs(v) > d->box_q1) {
                stop(e, PDB_EXC_STOP_Q1, v);
            } else if (fabs(dq1) > d->box_dq1) {
                stop(e, PDB_EXC_STOP_DQ1, dq1);
            } else if (fabs(dq2) > d->box_dq2) {
                stop(e, PDB_EXC_STOP_DQ2, dq2);
            }
        }
        if (e->status == PDB_EXC_PLAYING && e->k >= d->K) {
            e->status = PDB_EXC_ENDED;
            e->k_end = e->k;
        }
    }
    if (e->status != PDB_EXC_PLAYING) {
        if (e->u_prev == 0.0 || e->k >= e->k_end + PDB_EXC_RAMP_MAX) {
            *u = 0.0;
            return 0;
        }
        *u = limit(d, 0.0, e->u_prev);
    } else {
        *u = limit(d, d->s[e->k] - d->kp * (q[0] - d->q1_ref) - d->kd * dq1, e->u_prev);
    }
    e->u_prev = *u;
    e->q_prev[0] = q[0];
    e->q_prev[1] = q[1];
    ++e->k;
    return 1;
}
