/* pdb_rig.c: one closed loop of the generated controller on a simulated rig (pdb_rig.h). */
#include "pdb_rig.h"

#include <math.h>
#include <signal.h>
#include <string.h>

#include "pdb_plant.h"

#define PI 3.14159265358979323846

/* --- the noise stream: xoshiro256** (Blackman and Vigna), seeded by splitmix64 --- */

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

void pdb_rng_seed(pdb_rng_t *r, uint64_t seed)
{
    int i;
    for (i = 0; i < 4; ++i) r->s[i] = splitmix64(&seed);
}

uint64_t pdb_rng_next(pdb_rng_t *r)
{
    uint64_t *s = r->s;
    const uint64_t out = rotl(s[1] * 5u, 7) * 9u;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return out;
}

double pdb_rng_uniform(pdb_rng_t *r) { return (double)(pdb_rng_next(r) >> 11) * 0x1.0p-53; }

double pdb_rng_normal(pdb_rng_t *r)
{
    const double u1 = 1.0 - pdb_rng_uniform(r);   /* (0, 1]: log is finite */
    const double u2 = pdb_rng_uniform(r);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * PI * u2);
}

/* --- helpers --- */

static double wrap(double a)
{
    double w = fmod(a + PI, 2.0 * PI);
    if (w < 0) w += 2.0 * PI;
    return w - PI;
}

static int finite4(const double v[4])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]) && isfinite(v[3]);
}

/* seconds -> samples; only for values pdb_rig_check has bounded (no overflowing cast) */
static long samples_of(double seconds) { return (long)floor(seconds / PDB_T + 0.5); }

static int glitches_on(const pdb_rig_spec_t *s)
{
    return s->glitch_rate > 0 || s->nonfinite_rate > 0 || s->dropout_rate > 0 || s->freeze_rate > 0;
}

const char *pdb_rig_check(const pdb_rig_spec_t *s)
{
    int i;
    if (s == NULL) return "spec is NULL";
    if (!(isfinite(s->duration) && s->duration > 0 && samples_of(s->duration) >= 1
          && s->duration < 1e6))
        return "duration must be finite, at least one sample and below 1e6 s";
    for (i = 0; i < PDB_TRUTH_NP; ++i)
        if (!isfinite(s->p[i])) return "truth parameters must be finite";
    if (!(s->p[PDB_TRUTH_P_COULOMB_WIDTH] > 0)) return "coulomb_width must be > 0";
    if (!(isfinite(s->offset) && isfinite(s->deadband) && s->deadband >= 0))
        return "offset must be finite and deadband finite and >= 0";
    if (s->act_delay < 0 || s->act_delay > PDB_RIG_MAX_DELAY
        || s->meas_delay < 0 || s->meas_delay > PDB_RIG_MAX_DELAY)
        return "delays must be within [0, PDB_RIG_MAX_DELAY] samples";
    if (s->meas_kind != PDB_MEAS_STATE && s->meas_kind != PDB_MEAS_ENCODER)
        return "meas_kind must be 0 (state) or 1 (encoder)";
    if (s->angle_step != 0 && s->angle_step != 1) return "angle_step must be 0 or 1";
    for (i = 0; i < 2; ++i) {
        if (s->meas_kind == PDB_MEAS_ENCODER && !(isfinite(s->counts[i]) && s->counts[i] >= 1))
            return "encoder counts must be >= 1";
        if (!(s->zero[i] >= 0 && s->zero[i] < 1)) return "encoder zero phase must be in [0, 1)";
    }
    for (i = 0; i < 4; ++i)
        if (!(isfinite(s->noise[i]) && s->noise[i] >= 0)) return "noise std must be finite, >= 0";
    if (!(isfinite(s->rate_tau) && s->rate_tau >= 0)) return "rate_tau must be finite, >= 0";
    if (!finite4(s->x0) || !finite4(s->kick)) return "x0 and kick must be finite";
    if (s->start_mode != PDB_MODE_SWINGUP && s->start_mode != PDB_MODE_BALANCING)
        return "start_mode must be 0 (swing-up) or 1 (balancing)";
    if (!(isfinite(s->tol) && s->tol > 0)) return "tol must be finite, > 0";
    if (!(isfinite(s->hold) && s->hold >= 0 && s->hold <= s->duration
          && isfinite(s->window) && s->window > 0 && s->window <= s->duration))
        return "hold must be in [0, duration] and window in (0, duration]";
    if (samples_of(s->window) < 1) return "window must hold at least one sample";
    if (samples_of(s->window) > PDB_RIG_MAX_WINDOW || samples_of(s->hold) > PDB_RIG_MAX_WINDOW)
        return "window and hold must each hold at most PDB_RIG_MAX_WINDOW samples";
    for (i = 0; i < 2; ++i)
        if (!(isfinite(s->angle_offset[i]) && fabs(s->angle_offset[i]) <= 100.0))
            return "angle_offset must be finite, |.| <= 100 rad";
    if (s->inject < PDB_INJECT_NONE || s->inject > PDB_INJECT_NONFINITE) return "inject unknown";
    if (!(isfinite(s->glitch_rate) && s->glitch_rate >= 0 && isfinite(s->nonfinite_rate)
          && s->nonfinite_rate >= 0 && isfinite(s->dropout_rate) && s->dropout_rate >= 0
          && isfinite(s->freeze_rate) && s->freeze_rate >= 0))
        return "glitch rates must be finite, >= 0";
    if (!(isfinite(s->glitch_size[0]) && isfinite(s->glitch_size[1]) && s->glitch_size[0] >= 0
          && s->glitch_size[0] <= s->glitch_size[1] && s->glitch_size[1] <= 100.0))
        return "glitch_size must be a range within [0, 100] rad";
    if (glitches_on(s)) {
        if (s->meas_kind != PDB_MEAS_ENCODER || s->angle_step != 1)
            return "glitches need encoder angles to the angle step (meas_kind 1, angle_step 1)";
        if (s->dropout_max < 1 || s->dropout_max > 100000 || s->freeze_max < 1 || s->freeze_max > 100000)
            return "dropout_max and freeze_max must be in [1, 100000] samples";
    }
    return NULL;
}

/* --- the measurement chain --- */

typedef struct {
    double q_prev[2];   /* last quantized angles (encoder) */
    double rate[2];     /* differenced (and filtered) rates */
    double filt;        /* low-pass coefficient exp(-T / tau), 0 without the filter */
    double buf[PDB_RIG_MAX_DELAY + 1][4];   /* measurements, ring */
} chain_t;

static void measure(const pdb_rig_spec_t *s, chain_t *c, pdb_rng_t *rng, long k,
                    const double x[4], double y[4])
{
    double n[4];
    int i;
    for (i = 0; i < 4; ++i) n[i] = pdb_rng_normal(rng);   /* always four: one stream layout */
    if (s->meas_kind == PDB_MEAS_STATE) {
        for (i = 0; i < 4; ++i) y[i] = x[i] + s->noise[i] * n[i];
        y[0] += s->angle_offset[0];
        y[2] += s->angle_offset[1];
        return;
    }
    for (i = 0; i < 2; ++i) {
        const double res = 2.0 * PI / s->counts[i];
        const double a = x[2 * i] + s->angle_offset[i] + s->noise[2 * i] * n[2 * i];
        const double q = res * (floor(a / res + s->zero[i]) - s->zero[i]);
        const double d = (k == 0) ? 0.0 : (q - c->q_prev[i]) / PDB_T;
        c->rate[i] = (k == 0) ? 0.0 : c->filt * c->rate[i] + (1.0 - c->filt) * d;
        c->q_prev[i] = q;
        y[2 * i] = q;
        y[2 * i + 1] = c->rate[i];
    }
}

/* --- the glitches of the encoder angles (their own stream; rig.py, _Glitches) --- */

typedef struct {
    pdb_rng_t rng;
    long drop_left, freeze_left;   /* samples of a dropout or a frozen span still to come */
    double held[2];                /* the frozen span's angles */
    double prev[2];                /* the last sample's angles as the chain measured them */
} glitch_t;

/* Sample k's angles y[0], y[2] as the glitches make them: 1 for a single-sample glitch
 * (a jump or a non-finite angle), 2 for a dropout or a freeze starting, else 0. Seven
 * uniforms per sample, always: one stream layout. */
static int glitch(const pdb_rig_spec_t *s, glitch_t *g, long k, double y[4])
{
    const double clean[2] = { y[0], y[2] };
    double r[7];
    int i, what = 0;
    for (i = 0; i < 7; ++i) r[i] = pdb_rng_uniform(&g->rng);
    if (k == 0) {
        g->prev[0] = clean[0];
        g->prev[1] = clean[1];
    }
    if (g->drop_left > 0) {
        --g->drop_left;
        y[0] = y[2] = NAN;
    } else if (g->freeze_left > 0) {
        --g->freeze_left;
        y[0] = g->held[0];
        y[2] = g->held[1];
    } else if (r[0] < s->dropout_rate * PDB_T) {
        g->drop_left = (long)floor(r[4] * (double)s->dropout_max);
        y[0] = y[2] = NAN;
        what = 2;
    } else if (r[1] < s->freeze_rate * PDB_T) {
        g->freeze_left = (long)floor(r[4] * (double)s->freeze_max);
        g->held[0] = g->prev[0];
        g->held[1] = g->prev[1];
        y[0] = g->held[0];
        y[2] = g->held[1];
        what = 2;
    } else if (r[2] < s->glitch_rate * PDB_T) {
        const double size = s->glitch_size[0] + (s->glitch_size[1] - s->glitch_size[0]) * r[5];
        y[r[4] < 0.5 ? 0 : 2] += r[6] < 0.5 ? -size : size;
        what = 1;
    } else if (r[3] < s->nonfinite_rate * PDB_T) {
        const int kind = (int)floor(r[5] * 3.0);
        double v = kind == 0 ? NAN : (kind == 1 ? INFINITY : 1e300);
        if (r[6] < 0.5) v = -v;
        y[r[4] < 0.5 ? 0 : 2] = v;
        what = 1;
    }
    g->prev[0] = clean[0];
    g->prev[1] = clean[1];
    return what;
}

static double actuate(const pdb_rig_spec_t *s, double u)
{
    double a = u;
    if (s->deadband > 0) a = (fabs(u) <= s->deadband) ? 0.0 : u - copysign(s->deadband, u);
    return a + s->offset;
}

/* the last L = max(W, H) samples' angle errors: the steady window is the last W of
 * them, the oscillation window all L */
static double win_err[2][PDB_RIG_MAX_WINDOW];

static void window_stats(long L, long W, double tol, pdb_rig_result_t *r)
{
    int j;
    long k;
    for (j = 0; j < 2; ++j) {
        double sq = 0, lo = INFINITY, hi = -INFINITY, mx = 0, sum = 0, olo = INFINITY,
               ohi = -INFINITY, mean, band;
        int flips = 0, side = 0;
        for (k = 0; k < L; ++k) {
            const double e = win_err[j][k];
            sum += e;
            if (e < olo) olo = e;
            if (e > ohi) ohi = e;
            if (k >= L - W) {
                sq += e * e;
                if (e < lo) lo = e;
                if (e > hi) hi = e;
                if (fabs(e) > mx) mx = fabs(e);
            }
        }
        mean = L > 0 ? sum / (double)L : 0.0;
        band = fmax(tol / 4.0, (ohi - olo) / 4.0);
        for (k = 0; k < L; ++k) {   /* a Schmitt trigger about the mean */
            const double d = win_err[j][k] - mean;
            if (d > band && side <= 0) {
                if (side < 0) ++flips;
                side = 1;
            } else if (d < -band && side >= 0) {
                if (side > 0) ++flips;
                side = -1;
            }
        }
        r->max_err[j] = W > 0 ? mx : NAN;
        r->rms_err[j] = W > 0 ? sqrt(sq / (double)W) : NAN;
        r->p2p_err[j] = W > 0 ? hi - lo : NAN;
        r->flips[j] = flips;
    }
}

/* --- one run --- */

int pdb_rig_run(const pdb_rig_spec_t *s, pdb_rig_result_t *r, pdb_rig_trace_fn trace, void *ctx)
{
    static pdb_ws_t ws;
    static chain_t chain;
    static double u_hist[PDB_RIG_MAX_DELAY + 1];
    static glitch_t gl;
    double x[4], y[4], xn[4], u_app, du_sq = 0.0, h = PDB_T;
    const double *arg[PDB_TRUTH_RK4_SZ_ARG];
    double *res[PDB_TRUTH_RK4_SZ_RES];
    int iw[PDB_TRUTH_RK4_SZ_IW + 1];
    double w[PDB_TRUTH_RK4_SZ_W + 1];
    pdb_rng_t rng;
    pdb_info_t info;
    long K, W, H, L, k, last_bad = -1, last_entry = -1, last_fall = -1, n_du = 0;
    long last_single = -1, glitch_window;
    int prev_mode, nonfinite = 0, i, glitching;

    if (r == NULL || pdb_rig_check(s) != NULL) return -1;
    memset(r, 0, sizeof *r);
    memset(&chain, 0, sizeof chain);
    memset(u_hist, 0, sizeof u_hist);
    K = samples_of(s->duration);
    W = samples_of(s->window);
    if (W > K) W = K;
    H = samples_of(s->hold);
    if (H > K) H = K;
    L = W > H ? W : H;
    chain.filt = s->rate_tau > 0 ? exp(-PDB_T / s->rate_tau) : 0.0;
    pdb_rng_seed(&rng, s->noise_seed);
    memset(&gl, 0, sizeof gl);
    glitching = glitches_on(s);
    if (glitching) pdb_rng_seed(&gl.rng, s->glitch_seed);
    glitch_window = samples_of(PDB_RIG_GLITCH_WINDOW);
    pdb_init(&ws);   /* also resets the QP solver: runs do not see each other */
    if (s->start_mode == PDB_MODE_BALANCING) pdb_set_history(&ws, PDB_MODE_BALANCING, 0.0, 0.0);
    prev_mode = s->start_mode;
    if (s->start_mode == PDB_MODE_BALANCING) last_entry = 0;
    memcpy(x, s->x0, sizeof x);
    r->switch_time = s->start_mode == PDB_MODE_BALANCING ? 0.0 : NAN;
    arg[0] = x; arg[1] = &u_app; arg[2] = s->p; arg[3] = &h;
    res[0] = xn;

    for (k = 0; k < K; ++k) {
        double u = 0.0, e0, e2;
        if (k == s->kick_k)
            for (i = 0; i < 4; ++i) x[i] += s->kick[i];
        if (s->inject != PDB_INJECT_NONE && k == (K > 10 ? 10 : K - 1)) {
            volatile long spin = 0;
            if (s->inject == PDB_INJECT_CRASH) raise(SIGSEGV);
            if (s->inject == PDB_INJECT_HANG) for (;;) ++spin;
            x[1] = NAN;
        }
        measure(s, &chain, &rng, k, x, chain.buf[k % (PDB_RIG_MAX_DELAY + 1)]);
        if (glitching) {
            const int g = glitch(s, &gl, k, chain.buf[k % (PDB_RIG_MAX_DELAY + 1)]);
            if (g != 0) ++r->glitches;
            if (g == 1) last_single = k;
        }
        memcpy(y, chain.buf[(k >= s->meas_delay ? k - s->meas_delay : 0) % (PDB_RIG_MAX_DELAY + 1)],
               sizeof y);
        if (s->angle_step) {
            const double q[2] = { y[0], y[2] };
            pdb_step_angles(&ws, q, &u, &info);
            memcpy(y, pdb_estimate(&ws), sizeof y);
        } else {
            pdb_step(&ws, y, &u, &info);
        }
        u_hist[k % (PDB_RIG_MAX_DELAY + 1)] = u;
        u_app = actuate(s, k >= s->act_delay ? u_hist[(k - s->act_delay) % (PDB_RIG_MAX_DELAY + 1)]
                                             : 0.0);
        if (trace != NULL) trace(ctx, k, x, y, u, u_app, &info);

        /* the figures of sample k: the true state x_k and the mode the step chose */
        r->samples = k + 1;
        if (info.status >= 0 && info.status < 7) ++r->status_counts[info.status];
        if (fabs(u) > r->max_abs_u) r->max_abs_u = fabs(u);
        if (info.iterations > r->qp_iter_max) r->qp_iter_max = info.iterations;
        if (info.mode == PDB_MODE_BALANCING && prev_mode != PDB_MODE_BALANCING) {
            ++r->catches;
            last_entry = k;
            if (isnan(r->switch_time)) r->switch_time = (double)k * PDB_T;
        }
        if (info.mode != PDB_MODE_BALANCING && prev_mode == PDB_MODE_BALANCING) {
            ++r->falls;
            last_fall = k;
            if (last_single >= 0 && k - last_single <= glitch_window) ++r->glitch_falls;
        }
        e0 = wrap(x[0] - PDB_Q1_REF);
        e2 = wrap(x[2] - PDB_Q2_REF);
        if (info.mode != PDB_MODE_BALANCING || fabs(e0) > s->tol || fabs(e2) > s->tol) last_bad = k;
        if (k >= K - L) {
            win_err[0][k - (K - L)] = e0;
            win_err[1][k - (K - L)] = e2;
            if (k > K - W && info.mode == PDB_MODE_BALANCING && prev_mode == PDB_MODE_BALANCING) {
                const double du = u - u_hist[(k - 1) % (PDB_RIG_MAX_DELAY + 1)];
                du_sq += du * du;
                ++n_du;
            }
        }
        prev_mode = info.mode;

        pdb_truth_rk4(arg, res, iw, w, 0);
        if (!finite4(xn) || !isfinite(u_app)) {
            nonfinite = 1;
            break;
        }
        memcpy(x, xn, sizeof x);
    }

    window_stats(nonfinite ? 0 : L, nonfinite ? 0 : W, s->tol, r);
    r->chatter = n_du > 0 ? sqrt(du_sq / (double)n_du) : NAN;
    r->settling_time = NAN;
    r->kick_recovery = NAN;
    if (nonfinite) {
        r->run_class = PDB_RUN_NONFINITE;
    } else if (r->catches == 0 && s->start_mode != PDB_MODE_BALANCING) {
        r->run_class = PDB_RUN_NEVER_SWITCHED;
    } else if (prev_mode != PDB_MODE_BALANCING) {
        r->run_class = PDB_RUN_FELL;
    } else if (last_entry > K - H) {   /* balancing at the end, but caught within the hold */
        r->run_class = PDB_RUN_CAUGHT_LATE;
    } else if (r->max_err[0] <= s->tol && r->max_err[1] <= s->tol) {
        r->run_class = PDB_RUN_SUCCESS;
        r->settling_time = (double)(last_bad + 1) * PDB_T;
    } else if (r->flips[0] >= 3 || r->flips[1] >= 3) {   /* 1.5 periods or more */
        r->run_class = PDB_RUN_LIMIT_CYCLE;
    } else {
        r->run_class = PDB_RUN_NOT_SETTLED;
    }
    if (!nonfinite && s->kick_k >= 0 && s->kick_k < K && prev_mode == PDB_MODE_BALANCING
        && r->run_class != PDB_RUN_FELL && r->run_class != PDB_RUN_CAUGHT_LATE)
        r->kick_recovery = (last_fall >= s->kick_k) ? (double)(last_entry - s->kick_k) * PDB_T : 0.0;
    return 0;
}
