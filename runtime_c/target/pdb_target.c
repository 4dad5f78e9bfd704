/*
 * pdb_target.c: the xPC-like real-time target. A periodic loop at the design's T
 * on absolute CLOCK_MONOTONIC deadlines (no drift): read the sensors, run the
 * controller step, write the actuator, record telemetry.
 *
 *   pendubot_target [--duration S] [--driver sim|udp] [--log FILE] [--priority P]
 *                   [--overrun-limit N] [--x0 q1,dq1,q2,dq2] [--excite 0|1]
 *                   sim: [--disturbance NM] [--noise-angle RAD] [--noise-rate RAD_S]
 *                        [--counts-per-rev N] [--seed S] [--angles-only 0|1]
 *                        [--truth-params P1,...,P14]  the plant: the campaign's truth plant
 *                        (pdb_truth_rk4, its parameters in pdb_truth.h order) instead of
 *                        the design's model
 *                   udp: [--plant-host IP] [--plant-port P] [--local-port P]
 *                        [--timeout-ms MS] [--connect-ms MS]
 *                        [--max-angle RAD] [--max-rate RAD_S]   plausibility limits of a
 *                        measurement (default 1000 rad, 1000 rad/s; 0: off); one beyond
 *                        them is dropped and flagged (io flag 16), as a bad packet is
 *
 * Real time: memory is locked and SCHED_FIFO requested; when the process is not
 * allowed them it says so in one warning line and runs best effort.
 * Overruns (a step that ends after the next release time) are counted; the
 * releases it missed are skipped, not made up in a burst, so two steps never run
 * back to back; after --overrun-limit overruns in a row (default 10) the target
 * stops with the torque at zero (exit status 3).
 * No measurement for longer than the driver's timeout: the controller gets a
 * non-finite measurement, so its documented fallback ramps the torque to zero at
 * the rate bound (PDB_ERR_NONFINITE) until measurements return.
 * SIGINT/SIGTERM: the loop ends at the next step, the actuator is set to zero and
 * the log is written. Telemetry is kept in a static buffer (no allocation in the
 * loop) and written after the loop: one CSV row per step.
 * Excitation (--excite 1, only in a target built with an experiment: CMake
 * -DPDB_EXCITE_DIR=DIR, DIR/pdb_excite_data.c from `pendubot excite --emit-c DIR`):
 * instead of the controller, each step plays the experiment from the measured
 * angles (pdb_excite.h), with any driver, and logs it as the controller's steps
 * are logged (mode 0, status: pdb_exc_status_t). Its length is its data's (no
 * --duration); the sim plant starts hanging at rest unless --x0 is given. It ends
 * when the torque is back at 0 after the signal (exit 0) or after a stop: a measured
 * angle or rate left the box, or no finite measurement (exit 4).
 * Route (pendubot_target_route, this file built with -DPDB_ROUTE against libpdb_route.a, for
 * controller.kind = "nmpc"): the route supervisor (pdb_route.h) in the controller's place,
 *   [--route A,B,...] the equilibria (default down-down,mid,up-up; names of pdb_route_data.h)
 *   [--dwell S] s held at each (default 2), [--settle S] (0.5), [--tol-angle RAD] (0.05),
 *   [--tol-rate RAD_S] (0.5), [--leg-timeout S] (10): nmpc/route.py's RouteSpec.
 * It logs the leg index as the mode, the torque's source's status as the status; after the
 * route ends the NMPC holds its last equilibrium until --duration is over.
 * Exit status: 0 done, 1 driver failed to start, 2 bad arguments, 3 overrun limit,
 * 4 the excitation stopped (the box, or no measurement).
 */
#define _GNU_SOURCE

#include <errno.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "pdb_controller.h"
#ifdef PDB_ROUTE
#include "pdb_route.h"
#endif
#include "pdb_driver.h"
#include "pdb_driver_sim.h"
#include "pdb_driver_udp.h"
#ifdef PDB_EXCITE
#include "pdb_excite.h"
#endif

#define MAX_STEPS 360000L   /* one hour at 100 Hz */
#define NS_PER_S 1000000000LL

typedef struct {
    double t;            /* release time since the first release, s */
    double y[4];
    double u;
    int32_t exec_ns, jitter_ns;
    int16_t mode, status, iterations;
    uint8_t overrun, io_flags;
} record_t;

static record_t telemetry[MAX_STEPS];
static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static int64_t ts_ns(const struct timespec *t)
{
    return (int64_t)t->tv_sec * NS_PER_S + t->tv_nsec;
}

static struct timespec ns_ts(int64_t ns)
{
    struct timespec t;
    t.tv_sec = (time_t)(ns / NS_PER_S);
    t.tv_nsec = (long)(ns % NS_PER_S);
    return t;
}

static int64_t now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return ts_ns(&t);
}

static int parse_double(const char *s, double *v)
{
    char *end;
    errno = 0;
    *v = strtod(s, &end);
    return errno == 0 && end != s && *end == '\0' && isfinite(*v);
}

static int parse_long(const char *s, long *v)
{
    char *end;
    errno = 0;
    *v = strtol(s, &end, 10);
    return errno == 0 && end != s && *end == '\0';
}

/* "a,b,...": n finite numbers and nothing else */
static int parse_list(const char *s, double *x, int n)
{
    char buf[1024], *tok, *save = NULL;
    int i = 0;
    if (strlen(s) >= sizeof buf) {
        return 0;
    }
    strcpy(buf, s);
    for (tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        if (i >= n || !parse_double(tok, &x[i])) {
            return 0;
        }
        ++i;
    }
    return i == n;
}

#ifndef PDB_ROUTE
/* the controller's step on what the driver read (y: in, and out: the state acted on) */
static void control_step(pdb_ws_t *ws, uint32_t io, double y[4], double *u, pdb_info_t *info)
{
    if (io & PDB_IO_TIMEOUT) {
        double none[4] = {NAN, NAN, NAN, NAN};   /* no measurement: the ramp to zero */
        (void)pdb_step(ws, none, u, info);
    } else if (io & PDB_IO_ANGLES) {   /* angles only: the configured estimator */
        const double q[2] = {y[0], y[2]};
        (void)pdb_step_angles(ws, q, u, info);
        memcpy(y, pdb_estimate(ws), 4 * sizeof y[0]);   /* the log: the state acted on */
    } else {
        (void)pdb_step(ws, y, u, info);
    }
}
#endif

#ifdef PDB_ROUTE
static pdb_route_t route;

/* the route supervisor's step in the controller's place (the same inputs) */
static void route_step(uint32_t io, double y[4], double *u, pdb_info_t *info)
{
    pdb_route_out_t out;
    if (io & PDB_IO_TIMEOUT) {
        const double none[2] = {NAN, NAN};
        (void)pdb_route_step_angles(&route, none, &out);
    } else if (io & PDB_IO_ANGLES) {
        const double q[2] = {y[0], y[2]};
        (void)pdb_route_step_angles(&route, q, &out);
        memcpy(y, pdb_route_estimate(&route), 4 * sizeof y[0]);
    } else {
        (void)pdb_route_step(&route, y, &out);
    }
    *u = out.u;
    info->mode = out.leg;
    info->status = out.status;
    info->iterations = out.iterations;
}

/* "a,b,c": equilibrium names of pdb_route_data.h into spec->legs (no empty name) */
static int parse_route(const char *s, pdb_route_spec_t *spec)
{
    char buf[256], *tok, *save = NULL;
    int n = 0, j;
    const size_t len = strlen(s);
    if (len == 0 || len >= sizeof buf || s[0] == ',' || s[len - 1] == ',' || strstr(s, ",,") != NULL) {
        return 0;
    }
    strcpy(buf, s);
    for (tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        if (n > PDB_ROUTE_LEGS_MAX) {
            return 0;
        }
        for (j = 0; j < PDB_ROUTE_N_EQ && strcmp(tok, PDB_ROUTE_EQ_NAME[j]) != 0; ++j) {
        }
        if (j == PDB_ROUTE_N_EQ || (n > 0 && spec->legs[n - 1] == j)) {
            return 0;
        }
        spec->legs[n++] = j;
    }
    spec->n_legs = n - 1;
    return n >= 2;
}
#endif

#ifdef PDB_EXCITE
static pdb_exc_t exc;

/* the experiment's step on the measured angles; 0 when it is over */
static int excite_step(uint32_t io, const double y[4], double *u, pdb_info_t *info)
{
    double q[2];
    q[0] = (io & PDB_IO_TIMEOUT) ? NAN : y[0];
    q[1] = (io & PDB_IO_TIMEOUT) ? NAN : y[2];
    if (!pdb_exc_step(&exc, q, u)) {
        return 0;
    }
    info->mode = 0;
    info->status = exc.status;
    info->iterations = 0;
    return 1;
}
#else
static int excite_step(uint32_t io, const double y[4], double *u, pdb_info_t *info)
{
    (void)io;
    (void)y;
    (void)info;
    *u = 0.0;
    return 0;   /* never called: --excite 1 is refused without an experiment */
}
#endif

static int32_t sat32(int64_t v)
{
    return v > INT32_MAX ? INT32_MAX : (v < INT32_MIN ? INT32_MIN : (int32_t)v);
}

static int bad(const char *opt, const char *val, const char *why)
{
    fprintf(stderr, "pendubot_target: %s = %s: %s\n", opt, val, why);
    return 2;
}

static void realtime_setup(int priority)
{
    struct sched_param sp;
    int locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
    int fifo;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = priority;
    fifo = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
    if (!locked || !fifo) {
        fprintf(stderr, "pendubot_target: warning: %s%s%s: running best effort\n",
                locked ? "" : "memory not locked", (!locked && !fifo) ? ", " : "",
                fifo ? "" : "no SCHED_FIFO (needs CAP_SYS_NICE or rtprio)");
    }
}

static int write_log(const char *path, long n, const pdb_driver_t *drv, const double final_y[4],
                     const char *what)
{
    FILE *f = fopen(path, "w");
    long k;
    if (f == NULL) {
        perror("pendubot_target: log");
        return -1;
    }
    fprintf(f, "# pendubot_target log: design %s, backend %s, driver %s, T %.17g s%s\n",
            pdb_design_hash(), pdb_qp_backend(), drv->name, PDB_T, what);
    /* t: the step's release time (wall clock, from the first release); sample k of the
     * plant is at k T (the plants advance one period per command) */
    fprintf(f, "k,t,q1,dq1,q2,dq2,u,mode,status,qp_iterations,exec_us,jitter_us,overrun,io_flags\n");
    for (k = 0; k < n; ++k) {
        const record_t *r = &telemetry[k];
        fprintf(f, "%ld,%.6f,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%d,%.3f,%.3f,%d,%d\n", k,
                r->t, r->y[0], r->y[1], r->y[2], r->y[3], r->u, r->mode, r->status,
                r->iterations, r->exec_ns / 1e3, r->jitter_ns / 1e3, r->overrun, r->io_flags);
    }
    fprintf(f, "# final,%.17g,%.17g,%.17g,%.17g\n", final_y[0], final_y[1], final_y[2], final_y[3]);
    return fclose(f);
}

int main(int argc, char **argv)
{
#ifdef PDB_ROUTE
    static pdb_route_spec_t spec;
#else
    static pdb_ws_t ws;
#endif
    static pdb_sim_t sim;
    static pdb_udp_t udp;
    pdb_driver_t drv;
    double duration = 10.0, timeout_ms = 50.0, final_y[4];
    const char *driver = "sim", *log_path = "telemetry.csv";
    long priority = 80, overrun_limit = 10, steps, k, overruns = 0, in_a_row = 0, skipped = 0;
    int64_t period = (int64_t)llround(PDB_T * 1e9), release, first_release, worst_exec = 0, worst_jitter = 0;
    int i, exit_status = 0, excite = 0, duration_given = 0, x0_given = 0;
    char what[160] = "";
    struct sigaction sa;

    sim.x[0] = PDB_X0_Q1;
    sim.x[1] = PDB_X0_DQ1;
    sim.x[2] = PDB_X0_Q2;
    sim.x[3] = PDB_X0_DQ2;
    udp.plant_host = "127.0.0.1";
    udp.plant_port = 47110;
    udp.connect_ms = 2000;
    udp.max_angle = 1000.0;   /* a multi-turn encoder may count many turns; 1e3 rad is 159 */
    udp.max_rate = 1000.0;    /* no pendubot link turns at 160 rev/s */
    udp.fd = -1;
#ifdef PDB_ROUTE
    {
        static const char *route_opts[] = {"--route", "--dwell", "--settle", "--tol-angle",
                                           "--tol-rate", "--leg-timeout"};
        /* each value's range (pdb_route_set's; the tolerances at PDB_ROUTE_MARGIN >= 1e-6) */
        static const double lo[] = {0.0, 0.0, 0.0, 1.25e-6, 1.25e-6, 0.01};
        static const double hi[] = {0.0, 600.0, 60.0, 3.141592653589793, 100.0, 3600.0};
        static const char *why[] = {"", "must be 0..600 s", "must be 0..60 s", "must be 1.25e-6..pi rad",
                                    "must be 1.25e-6..100 rad/s", "must be 0.01..3600 s"};
        double dwell = 2.0, *val[6];
        int j;
        val[0] = NULL;
        val[1] = &dwell;
        val[2] = &spec.settle;
        val[3] = &spec.tol_angle;
        val[4] = &spec.tol_rate;
        val[5] = &spec.leg_timeout;
        memset(&spec, 0, sizeof spec);
        (void)parse_route("down-down,mid,up-up", &spec);
        spec.settle = 0.5;
        spec.tol_angle = 0.05;
        spec.tol_rate = 0.5;
        spec.leg_timeout = 10.0;
        for (i = 1; i + 1 < argc; i += 2) {   /* the route's options first; the rest below */
            for (j = 0; j < 6 && strcmp(argv[i], route_opts[j]) != 0; ++j) {
            }
            if (j == 0 && !parse_route(argv[i + 1], &spec)) {
                return bad(argv[i], argv[i + 1], "must be 2 to 9 equilibria (down-down, mid, up-down, "
                           "up-up), comma-separated, no two in a row the same");
            }
            if (j > 0 && j < 6 && (!parse_double(argv[i + 1], val[j]) || *val[j] < lo[j] || *val[j] > hi[j])) {
                return bad(argv[i], argv[i + 1], why[j]);
            }
            if (j < 6) {   /* taken: blanked for the loop below */
                argv[i] = NULL;
            }
        }
        for (j = 0; j < PDB_ROUTE_LEGS_MAX; ++j) {
            spec.dwell[j] = dwell;
        }
    }
#endif
    for (i = 1; i < argc; ++i) {
        const char *o = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        double d;
        long l;
        if (o == NULL) {   /* a route option, taken above */
            ++i;
            continue;
        }
        if (v == NULL) {
            fprintf(stderr, "pendubot_target: %s: needs a value (every option takes one)\n", o);
            return 2;
        }
        ++i;
        if (strcmp(o, "--duration") == 0) {
            if (!parse_double(v, &duration) || duration <= 0 || duration * (1.0 / PDB_T) > MAX_STEPS) {
                return bad(o, v, "must be > 0 s and at most one hour");
            }
            duration_given = 1;
        } else if (strcmp(o, "--excite") == 0) {
            if (strcmp(v, "0") != 0 && strcmp(v, "1") != 0) {
                return bad(o, v, "must be 0 or 1");
            }
            excite = v[0] == '1';
#ifndef PDB_EXCITE
            if (excite) {
                return bad(o, v, "this target was built without an experiment "
                           "(pendubot target run --excite DIR builds one: CMake -DPDB_EXCITE_DIR=DIR)");
            }
#endif
        } else if (strcmp(o, "--truth-params") == 0) {
            if (!parse_list(v, sim.p, PDB_TRUTH_NP)) {
                return bad(o, v, "must be the truth plant's parameters: 14 finite numbers "
                           "(m1,l1,lc1,I1,b1,m2,l2,lc2,I2,b2,g,coulomb1,coulomb2,coulomb_width)");
            }
            for (l = 0; l < PDB_TRUTH_NP; ++l) {
                const int friction = l == PDB_TRUTH_P_B1 || l == PDB_TRUTH_P_B2
                                     || l == PDB_TRUTH_P_COULOMB1 || l == PDB_TRUTH_P_COULOMB2;
                if (friction ? sim.p[l] < 0.0 : !(sim.p[l] > 0.0)) {
                    return bad(o, v, "masses, lengths, inertias, g and the width must be > 0, "
                               "frictions >= 0");
                }
            }
            sim.truth = 1;
        } else if (strcmp(o, "--driver") == 0) {
            if (strcmp(v, "sim") != 0 && strcmp(v, "udp") != 0) {
                return bad(o, v, "must be sim or udp");
            }
            driver = v;
        } else if (strcmp(o, "--log") == 0) {
            log_path = v;
        } else if (strcmp(o, "--priority") == 0) {
            if (!parse_long(v, &priority) || priority < 1 || priority > 99) {
                return bad(o, v, "must be within 1..99");
            }
        } else if (strcmp(o, "--overrun-limit") == 0) {
            if (!parse_long(v, &overrun_limit) || overrun_limit < 1) {
                return bad(o, v, "must be >= 1");
            }
        } else if (strcmp(o, "--x0") == 0) {
            if (!parse_list(v, sim.x, 4)) {
                return bad(o, v, "must be q1,dq1,q2,dq2 (four finite numbers)");
            }
            x0_given = 1;
        } else if (strcmp(o, "--disturbance") == 0) {
            if (!parse_double(v, &sim.disturbance)) {
                return bad(o, v, "must be a finite torque, N m");
            }
        } else if (strcmp(o, "--noise-angle") == 0 || strcmp(o, "--noise-rate") == 0) {
            if (!parse_double(v, &d) || d < 0) {
                return bad(o, v, "must be a standard deviation >= 0");
            }
            *(o[8] == 'a' ? &sim.noise_angle : &sim.noise_rate) = d;
        } else if (strcmp(o, "--counts-per-rev") == 0) {
            if (!parse_long(v, &sim.counts_per_rev) || sim.counts_per_rev < 0) {
                return bad(o, v, "must be >= 0 (0: no quantization)");
            }
        } else if (strcmp(o, "--angles-only") == 0) {
            if (strcmp(v, "0") != 0 && strcmp(v, "1") != 0) {
                return bad(o, v, "must be 0 or 1");
            }
            sim.angles_only = v[0] == '1';
        } else if (strcmp(o, "--seed") == 0) {
            if (!parse_long(v, &l) || l < 0) {
                return bad(o, v, "must be >= 0");
            }
            sim.rng = (uint64_t)l * 0x9E3779B97F4A7C15ULL + 1u;
        } else if (strcmp(o, "--plant-host") == 0) {
            udp.plant_host = v;
        } else if (strcmp(o, "--plant-port") == 0 || strcmp(o, "--local-port") == 0) {
            if (!parse_long(v, &l) || l < 0 || l > 65535) {
                return bad(o, v, "must be a port within 0..65535");
            }
            *(o[2] == 'p' ? &udp.plant_port : &udp.local_port) = (int)l;
        } else if (strcmp(o, "--timeout-ms") == 0) {
            if (!parse_double(v, &timeout_ms) || timeout_ms < 0 || timeout_ms > 60000) {
                return bad(o, v, "must be within 0..60000 ms");
            }
        } else if (strcmp(o, "--max-angle") == 0 || strcmp(o, "--max-rate") == 0) {
            if (!parse_double(v, &d) || d < 0) {
                return bad(o, v, "must be a finite limit >= 0 (0: no plausibility check)");
            }
            *(o[6] == 'a' ? &udp.max_angle : &udp.max_rate) = d;
        } else if (strcmp(o, "--connect-ms") == 0) {
            if (!parse_long(v, &l) || l < 1) {
                return bad(o, v, "must be >= 1 ms");
            }
            udp.connect_ms = (int)l;
        } else {
            return bad(o, v, "unknown option (see the comment at the top of pdb_target.c)");
        }
    }
    udp.timeout_steps = (int)lround(timeout_ms * 1e-3 / PDB_T);   /* in range: checked above */
    steps = lround(duration / PDB_T);
#ifdef PDB_EXCITE
    if (excite) {
        char why[200];
        if (duration_given) {
            return bad("--duration", "given", "an experiment's length is its data's: drop --duration");
        }
        if (pdb_exc_check(&pdb_exc_data, PDB_T, MAX_STEPS, why, sizeof why) != NULL) {
            fprintf(stderr, "pendubot_target: %s\n", why);
            return 2;
        }
        pdb_exc_init(&exc, &pdb_exc_data);
        steps = pdb_exc_data.K + PDB_EXC_RAMP_MAX + 1;
        if (!x0_given) {   /* hanging at rest */
            sim.x[0] = -1.57079632679489661923;
            sim.x[1] = sim.x[2] = sim.x[3] = 0.0;
        }
        snprintf(what, sizeof what, ", excitation %s (%s, %ld samples)", pdb_exc_data.id,
                 pdb_exc_data.kind, pdb_exc_data.K);
    }
#else
    (void)duration_given;
    (void)x0_given;
#endif
    drv = strcmp(driver, "udp") == 0 ? pdb_driver_udp(&udp) : pdb_driver_sim(&sim);

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    (void)sigaction(SIGINT, &sa, NULL);
    (void)sigaction(SIGTERM, &sa, NULL);

#ifdef PDB_ROUTE
    if (excite) {
        return bad("--excite", "1", "the route's target plays no experiment (pendubot_target does)");
    }
    if (pdb_route_init(&route) != PDB_ROUTE_OK) {
        fprintf(stderr, "pendubot_target: pdb_route_init failed\n");
        return 1;
    }
    if (pdb_route_set(&route, &spec) != PDB_ROUTE_OK || pdb_route_reset(&route) != PDB_ROUTE_OK) {
        fprintf(stderr, "pendubot_target: the route supervisor refused the route (pdb_route_set, "
                "pdb_route_reset)\n");
        return 1;
    }
    snprintf(what, sizeof what, ", route supervisor (pdb_route.c), %d legs", spec.n_legs);
#endif
#ifdef PDB_ROUTE
#define CONTROLLER_INIT_OK 1   /* pdb_route_init did the linear MPC's */
#else
#define CONTROLLER_INIT_OK (pdb_init(&ws) == PDB_OK)
#endif
    if (!CONTROLLER_INIT_OK || drv.open(drv.state) != 0) {
        drv.close(drv.state);
        return 1;
    }
    realtime_setup((int)priority);
    memset(telemetry, 0, sizeof telemetry);   /* fault the buffer in before the loop */

    release = now_ns() + period;
    first_release = release;
    for (k = 0; k < steps && !stop_requested; ++k) {
        struct timespec rt = ns_ts(release);
        int64_t wake, done;
        record_t *r = &telemetry[k];
        pdb_info_t info;
        double u = 0.0;
        uint32_t io;
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &rt, NULL) == EINTR && !stop_requested) {
        }
        if (stop_requested) {
            break;
        }
        wake = now_ns();
        io = drv.read(drv.state, (uint32_t)k, r->y);
        if (!excite) {
#ifdef PDB_ROUTE
            route_step(io, r->y, &u, &info);
#else
            control_step(&ws, io, r->y, &u, &info);
#endif
        } else if (!excite_step(io, r->y, &u, &info)) {
            break;   /* the experiment is over, the torque back at 0: this sample is not logged */
        }
        drv.write(drv.state, (uint32_t)k, u, info.status);
        done = now_ns();
        r->u = u;
        r->mode = (int16_t)info.mode;
        r->status = (int16_t)info.status;
        r->iterations = (int16_t)(info.iterations > 32767 ? 32767 : info.iterations);
        r->io_flags = (uint8_t)io;
        r->t = (double)(release - first_release) * 1e-9;
        r->exec_ns = sat32(done - wake);
        r->jitter_ns = sat32(wake - release);
        if (done - wake > worst_exec) {
            worst_exec = done - wake;
        }
        if (wake - release > worst_jitter) {
            worst_jitter = wake - release;
        }
        release += period;
        if (done > release) {           /* overrun: skip the releases already missed */
            r->overrun = 1;
            ++overruns;
            while (release < done) {
                release += period;
                ++skipped;
            }
            if (++in_a_row >= overrun_limit) {
                fprintf(stderr, "pendubot_target: %ld overruns in a row: stopping\n", in_a_row);
                exit_status = 3;
                ++k;
                break;
            }
        } else {
            in_a_row = 0;
        }
    }
    {   /* the last measurement (a remote plant answers the last command within
         * a fraction of a period), then the actuator to zero */
        struct timespec half = ns_ts(period / 2);
        (void)nanosleep(&half, NULL);
        if (drv.read(drv.state, (uint32_t)k, final_y) & PDB_IO_ANGLES) {
            final_y[1] = k > 0 ? telemetry[k - 1].y[1] : 0.0;   /* rates: the last estimate's */
            final_y[3] = k > 0 ? telemetry[k - 1].y[3] : 0.0;
        }
    }
    drv.write(drv.state, (uint32_t)k, 0.0, PDB_OK);
    drv.close(drv.state);
    if (write_log(log_path, k, &drv, final_y, what) != 0) {
        return 1;
    }
    printf("steps %ld of %ld%s, overruns %ld (skipped releases %ld), worst exec %.1f us, "
           "worst jitter %.1f us",
           k, steps, stop_requested ? " (stopped by signal)" : "", overruns, skipped,
           worst_exec / 1e3, worst_jitter / 1e3);
    if (strcmp(drv.name, "udp") == 0) {
        printf(", udp received %u, rejected bad %u, rejected old %u, rejected implausible %u, "
               "stale %u, timeout %u",
               udp.stats.received, udp.stats.rejected_bad, udp.stats.rejected_old,
               udp.stats.rejected_implausible, udp.stats.stale_steps, udp.stats.timeout_steps);
    }
#ifdef PDB_ROUTE
    {
        static const char *states[] = {"running", "complete", "a leg timed out"};
        int j;
        printf(", route %s", states[pdb_route_state(&route)]);
        for (j = 0; j < route.n_started; ++j) {
            const pdb_route_leg_t *lg = &route.legs[j];
            if (lg->k_reached >= 0) {
                printf("%s%s reached at %.2f s", j ? ", " : ": ", PDB_ROUTE_EQ_NAME[lg->target],
                       lg->k_reached * PDB_ROUTE_T);
            } else {
                printf("%s%s not reached", j ? ", " : ": ", PDB_ROUTE_EQ_NAME[lg->target]);
            }
        }
    }
#endif
#ifdef PDB_EXCITE
    if (excite) {
        printf(", excitation %.12s: %ld of %ld signal samples played, %s", pdb_exc_data.id,
               exc.k_end < 0 ? exc.k : exc.k_end, pdb_exc_data.K, pdb_exc_status_name(exc.status));
        if (exc.status >= PDB_EXC_STOP_Q1 && exc.status <= PDB_EXC_STOP_DQ2) {
            printf(" (measured %+.4g)", exc.stop_value);
        }
        if (exc.status >= PDB_EXC_STOP_Q1 && exit_status == 0) {
            exit_status = 4;
        }
    }
#endif
    printf("\n");
    return exit_status;
}
