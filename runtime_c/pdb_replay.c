/*
 * pdb_replay.c: a host tool that feeds recorded measurements to the controller
 * and prints what it returns, for verification (also under ASan/UBSan and
 * valgrind) and for timing. Not part of the controller: it may print.
 *
 *   pdb_replay [--repeat R] [--warmup W] [--lock] [--model-bench N] < input
 *
 * Input, one item per line ('#' starts a comment):
 *   q1 dq1 q2 dq2                  one controller step on this measured state
 *   angles Q1 Q2                   one angle step (pdb_step_angles: the estimator, then the step)
 *   history MODE U_PREV EPS        pdb_set_history (bumpless start of a case)
 *   reset                          pdb_reset
 * The whole input is run W times untimed and unprinted (default 0: warm caches
 * and faulted-in pages, as a real-time target has them after its start-up), then
 * R times (default 1), each time from pdb_reset. --lock locks the memory, asks
 * for SCHED_FIFO and pins to CPU 1 (each when allowed) before timing, as a
 * real-time target does.
 * Output, one line per step:
 *   u mode status iterations shortcut fallback ns
 * with u printed to round-trip (%.17g) and ns the step's wall time (CLOCK_MONOTONIC).
 * --model-bench N then times each generated model function N times and prints
 *   model NAME median_ns p99_ns max_ns
 * Exit status: 0, or 2 on bad input (the message names the line).
 */
#define _GNU_SOURCE   /* sched_setaffinity, for --lock */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

#include "pdb_controller.h"
#include "pdb_model.h"

#define MAX_ITEMS 400000   /* 100,000 cases of three lines each, and room */
#define MAX_BENCH 200000

enum { ITEM_STEP = 0, ITEM_HISTORY = 1, ITEM_RESET = 2, ITEM_ANGLES = 3 };

typedef struct {
    int kind;
    double v[4];
} item_t;

static item_t items[MAX_ITEMS];
static long samples[MAX_BENCH];

static long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long)t.tv_sec * 1000000000L + t.tv_nsec;
}

static int cmp_long(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

static int read_items(FILE *in, int *n_items)
{
    char line[512];
    int n = 0, lineno = 0;
    while (fgets(line, sizeof line, in) != NULL) {
        char *p = line, *hash = strchr(line, '#');
        item_t it;
        ++lineno;
        if (hash != NULL) {
            *hash = '\0';
        }
        while (*p == ' ' || *p == '\t') {
            ++p;
        }
        if (*p == '\n' || *p == '\r' || *p == '\0') {
            continue;
        }
        if (n >= MAX_ITEMS) {
            fprintf(stderr, "pdb_replay: line %d: more than %d items\n", lineno, MAX_ITEMS);
            return 2;
        }
        memset(&it, 0, sizeof it);
        if (strncmp(p, "reset", 5) == 0) {
            it.kind = ITEM_RESET;
        } else if (strncmp(p, "history", 7) == 0) {
            it.kind = ITEM_HISTORY;
            if (sscanf(p + 7, "%lf %lf %lf", &it.v[0], &it.v[1], &it.v[2]) != 3) {
                fprintf(stderr, "pdb_replay: line %d: expected 'history MODE U_PREV EPS'\n", lineno);
                return 2;
            }
        } else if (strncmp(p, "angles", 6) == 0) {
            it.kind = ITEM_ANGLES;
            if (sscanf(p + 6, "%lf %lf", &it.v[0], &it.v[1]) != 2) {
                fprintf(stderr, "pdb_replay: line %d: expected 'angles Q1 Q2'\n", lineno);
                return 2;
            }
        } else if (sscanf(p, "%lf %lf %lf %lf", &it.v[0], &it.v[1], &it.v[2], &it.v[3]) == 4) {
            it.kind = ITEM_STEP;
        } else {
            fprintf(stderr, "pdb_replay: line %d: expected four numbers q1 dq1 q2 dq2\n", lineno);
            return 2;
        }
        items[n++] = it;
    }
    *n_items = n;
    return 0;
}

static int replay(int n_items, int repeat, int quiet)
{
    static pdb_ws_t ws;
    int r, i;
    for (r = 0; r < repeat; ++r) {
        pdb_reset(&ws);
        for (i = 0; i < n_items; ++i) {
            const item_t *it = &items[i];
            if (it->kind == ITEM_RESET) {
                pdb_reset(&ws);
            } else if (it->kind == ITEM_HISTORY) {
                /* a whole mode 0, 1 or 2 (pdb_set_history decides which it takes): compared
                 * as a double, never cast when out of range */
                int mode = it->v[0] == 2.0 ? 2 : (it->v[0] == 1.0 ? 1 : (it->v[0] == 0.0 ? 0 : -1));
                if (pdb_set_history(&ws, mode, it->v[1], it->v[2]) != PDB_OK) {
                    fprintf(stderr, "pdb_replay: item %d: history %g %g %g refused\n", i + 1,
                            it->v[0], it->v[1], it->v[2]);
                    return 2;
                }
            } else {
                pdb_info_t info;
                double u = 0.0;
                long t0 = now_ns(), t1;
                if (it->kind == ITEM_ANGLES) {
                    (void)pdb_step_angles(&ws, it->v, &u, &info);
                } else {
                    (void)pdb_step(&ws, it->v, &u, &info);
                }
                t1 = now_ns();
                if (quiet) {
                    continue;
                }
                printf("%.17g %d %d %d %d %d %ld\n", u, info.mode, info.status, info.iterations,
                       info.shortcut, info.fallback, t1 - t0);
            }
        }
    }
    return 0;
}

/* one generated CasADi function: arguments x, u, h (as many as it takes) */
typedef int (*model_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static void bench_model(const char *name, model_fn fn, int n)
{
    const casadi_real *arg[8];
    casadi_real *res[8];
    casadi_int iw[64];
    casadi_real w[256], out[32];
    double x[4], u = 0.1, h = PDB_T;
    int k;
    arg[1] = &u;
    arg[2] = &h;
    res[0] = out;
    res[1] = out + 16;
    for (k = 0; k < n; ++k) {
        long t0, t1;
        /* a different state each call, so no call is a repeat of the last */
        x[0] = PDB_Q1_REF + 1e-4 * (k % 97);
        x[1] = 1e-3 * (k % 89);
        x[2] = PDB_Q2_REF - 1e-4 * (k % 83);
        x[3] = -1e-3 * (k % 79);
        arg[0] = x;
        t0 = now_ns();
        (void)fn(arg, res, iw, w, 0);
        t1 = now_ns();
        samples[k] = t1 - t0;
    }
    qsort(samples, (size_t)n, sizeof samples[0], cmp_long);
    printf("model %s %ld %ld %ld\n", name, samples[n / 2], samples[(int)(0.99 * (n - 1))], samples[n - 1]);
}

int main(int argc, char **argv)
{
    int repeat = 1, warmup = 0, lock = 0, model_n = 0, n_items = 0, i, st;
    for (i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--repeat") == 0 && i + 1 < argc) {
            repeat = atoi(argv[++i]);
        } else if (strcmp(argv[i], "--lock") == 0) {
            lock = 1;
        } else if (strcmp(argv[i], "--warmup") == 0 && i + 1 < argc) {
            warmup = atoi(argv[++i]);
        } else if (strcmp(argv[i], "--model-bench") == 0 && i + 1 < argc) {
            model_n = atoi(argv[++i]);
        } else {
            fprintf(stderr, "usage: pdb_replay [--repeat R] [--warmup W] [--lock] [--model-bench N] < input\n");
            return 2;
        }
    }
    if (repeat < 1 || warmup < 0 || model_n < 0 || model_n > MAX_BENCH) {
        fprintf(stderr, "pdb_replay: --repeat must be >= 1, --warmup >= 0 and --model-bench within 0..%d\n",
                MAX_BENCH);
        return 2;
    }
    /* the work arrays of bench_model must hold every function's */
    if (PDB_RK4_SZ_W > 256 || PDB_JAC_SZ_W > 256 || PDB_RK4_SZ_ARG > 8 || PDB_JAC_SZ_RES > 8) {
        fprintf(stderr, "pdb_replay: model work sizes exceed the bench buffers\n");
        return 2;
    }
    st = read_items(stdin, &n_items);
    if (st != 0) {
        return st;
    }
    if (lock) {
        /* best effort, as a real-time target does it: no page faults, no preemption by
         * ordinary processes, one core (each refused silently when not permitted) */
        struct sched_param sp;
        cpu_set_t cpus;
        (void)mlockall(MCL_CURRENT | MCL_FUTURE);
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = 80;
        (void)sched_setscheduler(0, SCHED_FIFO, &sp);
        CPU_ZERO(&cpus);
        CPU_SET(1, &cpus);
        (void)sched_setaffinity(0, sizeof cpus, &cpus);
    }
    if (warmup > 0) {
        st = replay(n_items, warmup, 1);
        if (st != 0) {
            return st;
        }
    }
    st = replay(n_items, repeat, 0);
    if (st != 0) {
        return st;
    }
    if (model_n > 0) {
        bench_model("pdb_f", pdb_f, model_n);
        bench_model("pdb_jac", pdb_jac, model_n);
        bench_model("pdb_rk4", pdb_rk4, model_n);
        bench_model("pdb_energy_total", pdb_energy_total, model_n);
        bench_model("pdb_energy_pendulum", pdb_energy_pendulum, model_n);
    }
    return 0;
}
