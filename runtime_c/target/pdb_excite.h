/*
 * pdb_excite.h: an excitation experiment played by the real-time target, from its data.
 *
 * The data (pdb_exc_data_t) is written by `pendubot excite --emit-c DIR` as
 * DIR/pdb_excite_data.c: the signal s_k as a const array and its safety data. At
 * sample k the experiment applies, from the two measured angles only,
 *
 *     u_k = rate_limit(sat(s_k - kp (q1m_k - q1_ref) - kd dq1m_k))
 *
 * dq1m the backward difference of q1m (0 at the first sample); sat clips to
 * [u_min, u_max], rate_limit keeps u_k - u_k-1 in [du_min, du_max]. When a measured
 * angle or rate leaves the box (|q1m - q1_ref| > box_q1, |dq1m| > box_dq1,
 * |dq2m| > box_dq2) or an angle is not finite (no measurement), the signal and the
 * PD stop and the torque returns to 0 at the rate bound; after the last sample of
 * the signal it returns to 0 the same way. It is over when the torque is back at 0
 * (or PDB_EXC_RAMP_MAX samples after the end or the stop). This is the law of
 * python/pendubot/ident/excitation.py (Player); the tests hold the two to the same
 * torques. No allocation, no I/O in pdb_exc_step.
 */
#ifndef PDB_EXCITE_H
#define PDB_EXCITE_H

#include <stddef.h>

#define PDB_EXC_RAMP_MAX 200    /* samples the torque may take back to 0 */

typedef struct {
    const char *id;         /* SHA-256 (hex) of the experiment's content (excitation.json's "id") */
    const char *kind;       /* "multisine" or "prbs" */
    long K;                 /* samples of the signal */
    const double *s;        /* the signal s_k, N m */
    double T;               /* s: the sample time it was made for (must be the design's) */
    double u_min, u_max;    /* N m: torque bounds */
    double du_min, du_max;  /* N m per sample: rate bounds */
    double kp, kd;          /* the arm's PD, N m/rad and N m s/rad */
    double q1_ref;          /* rad: the arm's centre */
    double box_q1, box_dq1, box_dq2;   /* rad, rad/s, rad/s */
} pdb_exc_data_t;

/* the status of a sample (the target's status column in excitation mode) */
typedef enum {
    PDB_EXC_PLAYING = 0,        /* the signal and the PD */
    PDB_EXC_ENDED = 1,          /* the signal is over: the torque returns to 0 */
    PDB_EXC_STOP_Q1 = 2,        /* stopped: |q1m - q1_ref| > box_q1; the torque returns to 0 */
    PDB_EXC_STOP_DQ1 = 3,       /* stopped: |dq1m| > box_dq1 */
    PDB_EXC_STOP_DQ2 = 4,       /* stopped: |dq2m| > box_dq2 */
    PDB_EXC_STOP_NO_MEAS = 5    /* stopped: an angle not finite, or no measurement */
} pdb_exc_status_t;

typedef struct {
    const pdb_exc_data_t *d;
    long k;                 /* the next sample */
    long k_end;             /* the sample the signal ended or the experiment stopped (-1: playing) */
    double u_prev;
    double q_prev[2];
    int status;             /* pdb_exc_status_t */
    double stop_value;      /* the measured value that left the box */
} pdb_exc_t;

/* NULL when d is playable at sample time T; else the reason, naming the bad value,
 * written into why (n bytes) and returned. */
const char *pdb_exc_check(const pdb_exc_data_t *d, double T, long max_samples, char *why, size_t n);
void pdb_exc_init(pdb_exc_t *e, const pdb_exc_data_t *d);
/* q: the measured angles of sample e->k (NAN when there is none). Returns 1 and the
 * torque to hold over the sample in *u, or 0 when the experiment is over (nothing to
 * apply; *u = 0). */
int pdb_exc_step(pdb_exc_t *e, const double q[2], double *u);
/* a word for a status ("playing", "ended", "q1 - q1_ref left the box", ...) */
const char *pdb_exc_status_name(int status);

/* the experiment compiled into this target (DIR/pdb_excite_data.c) */
extern const pdb_exc_data_t pdb_exc_data;

#endif /* PDB_EXCITE_H */
