/*
 * pdb_campaign: runs of the generated controller on simulated rigs, one per input line.
 *
 *     pdb_campaign [--trace FILE] < runs.txt > results.txt
 *     pdb_campaign --hash          the design hash it was built for
 *
 * Each input line is one run, `key=value` tokens (vectors comma-separated; all keys
 * of pdb_rig_spec_t, see KEYS below; a key not given is 0). Each run prints one line
 * `index=I class=C ...` and flushes it, so a caller that sees a run never finish
 * (a crash, a hang) knows which one it was. --trace writes every sample of every
 * run to FILE as CSV; --check only parses and checks the lines ("ok index=I" each).
 * Exit codes: 0 all runs done, 2 a bad line (named on stderr), 3 the results could
 * not be written.
 */
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pdb_rig.h"

#define LINE_MAX_LEN 8192

typedef enum { T_LONG, T_INT, T_DOUBLE, T_U64 } key_type_t;

typedef struct {
    const char *name;
    key_type_t type;
    size_t offset;
    int count;
} key_t_;

#define K_(name, type, count) { #name, type, offsetof(pdb_rig_spec_t, name), count }
static const key_t_ KEYS[] = {
    K_(index, T_LONG, 1), K_(duration, T_DOUBLE, 1), K_(p, T_DOUBLE, PDB_TRUTH_NP),
    K_(offset, T_DOUBLE, 1), K_(deadband, T_DOUBLE, 1), K_(act_delay, T_INT, 1),
    K_(meas_kind, T_INT, 1), K_(counts, T_DOUBLE, 2), K_(zero, T_DOUBLE, 2),
    K_(noise, T_DOUBLE, 4), K_(angle_offset, T_DOUBLE, 2), K_(meas_delay, T_INT, 1), K_(rate_tau, T_DOUBLE, 1), K_(angle_step, T_INT, 1),
    K_(noise_seed, T_U64, 1), K_(x0, T_DOUBLE, 4), K_(start_mode, T_INT, 1),
    K_(kick_k, T_LONG, 1), K_(kick, T_DOUBLE, 4), K_(tol, T_DOUBLE, 1), K_(hold, T_DOUBLE, 1),
    K_(window, T_DOUBLE, 1), K_(inject, T_INT, 1), K_(glitch_seed, T_U64, 1),
    K_(glitch_rate, T_DOUBLE, 1), K_(glitch_size, T_DOUBLE, 2), K_(nonfinite_rate, T_DOUBLE, 1),
    K_(dropout_rate, T_DOUBLE, 1), K_(dropout_max, T_INT, 1), K_(freeze_rate, T_DOUBLE, 1),
    K_(freeze_max, T_INT, 1),
};
#define N_KEYS ((int)(sizeof KEYS / sizeof KEYS[0]))
#define N_KEYS_MAX 64

static int parse_value(const key_t_ *key, char *text, pdb_rig_spec_t *spec)
{
    char *p = text, *end;
    int i;
    for (i = 0; i < key->count; ++i) {
        char *field = (char *)spec + key->offset;
        errno = 0;
        if (key->type == T_U64 && (*p == '-' || *p == '+')) return -1;   /* strtoull would wrap */
        switch (key->type) {
        case T_DOUBLE: {
            const double v = strtod(p, &end);
            /* ERANGE on underflow is a subnormal or 0: a value all the same */
            if (errno == ERANGE && fabs(v) < 1.0) errno = 0;
            ((double *)field)[i] = v;
            break;
        }
        case T_LONG: ((long *)field)[i] = strtol(p, &end, 10); break;
        case T_INT: {
            long v = strtol(p, &end, 10);
            if (v < -1000000 || v > 1000000) return -1;
            ((int *)field)[i] = (int)v;
            break;
        }
        case T_U64: ((uint64_t *)field)[i] = (uint64_t)strtoull(p, &end, 10); break;
        default: return -1;
        }
        if (end == p || errno != 0) return -1;
        if (i + 1 < key->count) {
            if (*end != ',') return -1;
            p = end + 1;
        } else if (*end != '\0') {
            return -1;
        }
    }
    return 0;
}

static int parse_line(char *line, pdb_rig_spec_t *spec, const char **bad)
{
    char *tok;
    int given[N_KEYS_MAX] = { 0 };
    memset(spec, 0, sizeof *spec);
    spec->kick_k = -1;
    for (tok = strtok(line, " \t\r\n"); tok != NULL; tok = strtok(NULL, " \t\r\n")) {
        char *eq = strchr(tok, '=');
        int i;
        *bad = tok;
        if (eq == NULL) return -1;
        *eq = '\0';
        for (i = 0; i < N_KEYS; ++i)
            if (strcmp(tok, KEYS[i].name) == 0) break;
        if (i == N_KEYS || given[i] || parse_value(&KEYS[i], eq + 1, spec) != 0) {
            *eq = '=';
            return -1;   /* unknown, given twice, or a bad value */
        }
        given[i] = 1;
    }
    return 0;
}

static void trace_row(void *ctx, long k, const double x[4], const double y[4], double u_cmd,
                      double u_applied, const pdb_info_t *info)
{
    FILE *f = (FILE *)ctx;
    fprintf(f, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%d\n",
            (double)k * PDB_T, x[0], x[1], x[2], x[3], y[0], y[1], y[2], y[3], u_cmd, u_applied,
            info->mode, info->status, info->iterations);
}

static int print_result(const pdb_rig_spec_t *s, const pdb_rig_result_t *r)
{
    int i;
    printf("index=%ld class=%d samples=%ld switch_time=%.17g settling_time=%.17g "
           "kick_recovery=%.17g catches=%d falls=%d max_err=%.17g,%.17g rms_err=%.17g,%.17g "
           "p2p_err=%.17g,%.17g flips=%d,%d chatter=%.17g max_abs_u=%.17g qp_iter_max=%d "
           "status_counts=",
           s->index, r->run_class, r->samples, r->switch_time, r->settling_time, r->kick_recovery,
           r->catches, r->falls, r->max_err[0], r->max_err[1], r->rms_err[0], r->rms_err[1],
           r->p2p_err[0], r->p2p_err[1], r->flips[0], r->flips[1], r->chatter,
           r->max_abs_u, r->qp_iter_max);
    for (i = 0; i < 7; ++i) printf("%ld%s", r->status_counts[i], i < 6 ? "," : " ");
    printf("glitches=%d glitch_falls=%d\n", r->glitches, r->glitch_falls);
    return (fflush(stdout) != 0 || ferror(stdout)) ? -1 : 0;
}

int main(int argc, char **argv)
{
    static char line[LINE_MAX_LEN + 2];   /* LINE_MAX_LEN characters, the newline, the NUL */
    FILE *trace = NULL;
    long lineno = 0;
    int a, check_only = 0;
    for (a = 1; a < argc; ++a) {
        if (strcmp(argv[a], "--hash") == 0) {
            printf("%s\n", pdb_design_hash());
            return 0;
        } else if (strcmp(argv[a], "--check") == 0) {
            check_only = 1;
        } else if (strcmp(argv[a], "--trace") == 0 && a + 1 < argc) {
            trace = fopen(argv[++a], "w");
            if (trace == NULL) {
                fprintf(stderr, "pdb_campaign: cannot write %s\n", argv[a]);
                return 2;
            }
            fprintf(trace, "t,q1,dq1,q2,dq2,y_q1,y_dq1,y_q2,y_dq2,u,u_applied,mode,status,qp_iterations\n");
        } else {
            fprintf(stderr, "usage: pdb_campaign [--check] [--trace FILE] < runs.txt | pdb_campaign --hash\n");
            return 2;
        }
    }
    while (fgets(line, sizeof line, stdin) != NULL) {
        pdb_rig_spec_t spec;
        pdb_rig_result_t res;
        const char *bad = "", *why;
        ++lineno;
        if (strchr(line, '\n') == NULL && !feof(stdin)) {
            fprintf(stderr, "pdb_campaign: line %ld: longer than %d characters\n", lineno, LINE_MAX_LEN);
            return 2;
        }
        {
            const size_t lead = strspn(line, " \t\r\n");
            if (line[lead] == '\0' || line[lead] == '#') continue;
        }
        if (parse_line(line, &spec, &bad) != 0) {
            fprintf(stderr, "pdb_campaign: line %ld: bad token %s\n", lineno, bad);
            return 2;
        }
        if ((why = pdb_rig_check(&spec)) != NULL) {
            fprintf(stderr, "pdb_campaign: line %ld (run %ld): %s\n", lineno, spec.index, why);
            return 2;
        }
        if (check_only) {
            printf("ok index=%ld\n", spec.index);
            continue;
        }
        pdb_rig_run(&spec, &res, trace != NULL ? trace_row : NULL, trace);
        if (print_result(&spec, &res) != 0) {
            fprintf(stderr, "pdb_campaign: writing the results failed\n");
            return 3;
        }
    }
    if (trace != NULL && fclose(trace) != 0) {
        fprintf(stderr, "pdb_campaign: writing the trace failed\n");
        return 2;
    }
    return 0;
}
