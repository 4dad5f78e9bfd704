/*
 * pdb_rig.h: one closed loop of the generated controller on a simulated rig.
 *
 * The rig is what the controller does not know: the truth plant of pdb_plant.c
 * with its own parameters (drawn per run by the campaign), an actuator (delay,
 * deadband, offset) and a measurement chain (full state with noise, or encoder
 * angles with rates by backward difference, a delay in samples). One run is a
 * pure function of its pdb_rig_spec_t: the noise comes from a seeded xoshiro256**
 * stream, and pdb_rig_run resets the controller and its QP solver first, so a run
 * gives the same bits whatever ran before it in the process.
 *
 * Hand-written C99, no malloc; the trace callback (may be NULL) sees every sample.
 */
#ifndef PDB_RIG_H
#define PDB_RIG_H

#include <stdint.h>

#include "pdb_controller.h"
#include "pdb_truth.h"

#define PDB_RIG_MAX_DELAY 16        /* samples of measurement or actuation delay */
#define PDB_RIG_MAX_WINDOW 20000    /* samples in the steady window */

typedef enum { PDB_MEAS_STATE = 0, PDB_MEAS_ENCODER = 1 } pdb_meas_kind_t;

/* Deliberate faults, to test that a campaign records them (never set by a scenario). */
typedef enum { PDB_INJECT_NONE = 0, PDB_INJECT_CRASH = 1, PDB_INJECT_HANG = 2,
               PDB_INJECT_NONFINITE = 3 } pdb_inject_t;

typedef struct {
    long index;                 /* the run's index in its campaign (reported back) */
    double duration;            /* s; K = round(duration / PDB_T) samples */
    double p[PDB_TRUTH_NP];     /* the truth plant's parameters (pdb_truth.h order) */
    double offset;              /* N m added to every applied torque */
    double deadband;            /* N m: |u| below it gives 0, above it u - sign(u) deadband */
    int act_delay;              /* samples between the controller's torque and the plant */
    int meas_kind;              /* pdb_meas_kind_t */
    double counts[2];           /* encoder counts per revolution, arm and pendulum */
    double zero[2];             /* encoder zero phase, in counts, [0, 1) */
    double angle_offset[2];     /* rad: the sensors' zero error (added to the true angles) */
    double noise[4];            /* std of the noise on q1, dq1, q2, dq2 (encoder: angles only) */
    int meas_delay;             /* samples between the measurement and the controller */
    double rate_tau;            /* s: first-order low-pass on the differenced rates (0: none) */
    int angle_step;             /* 1: the angles go to pdb_step_angles (the controller's own
                                   estimator); 0: the chain's full state to pdb_step */
    uint64_t noise_seed;
    double x0[4];               /* initial true state */
    int start_mode;             /* pdb_mode_t the controller starts in (balancing: set_history) */
    long kick_k;                /* sample at which kick[] is added to the true state (-1: none) */
    double kick[4];
    double tol;                 /* rad: success = balanced, angle errors <= tol over the window */
    double hold;                /* s the run must end balancing for */
    double window;              /* s: the steady window at the end (errors, RMS, chatter) */
    int inject;                 /* pdb_inject_t */
    /* glitches of the encoder angles (meas_kind encoder with angle_step only), drawn from
     * their own stream: with every rate 0 it is never drawn from */
    uint64_t glitch_seed;
    double glitch_rate;         /* single-sample jumps of one angle per second */
    double glitch_size[2];      /* rad: a jump's size range [lo, hi], either sign */
    double nonfinite_rate;      /* single non-finite samples of one angle per second
                                   (NaN, +-inf or +-1e300, equally likely) */
    double dropout_rate;        /* dropouts per second: both angles NaN */
    int dropout_max;            /* samples: a dropout's length, uniform in 1..dropout_max */
    double freeze_rate;         /* frozen spans per second: the last sample's angles repeated */
    int freeze_max;             /* samples: a span's length, uniform in 1..freeze_max */
} pdb_rig_spec_t;

#define PDB_RIG_GLITCH_WINDOW 0.5   /* s: a fall this soon after a single-sample glitch counts */

/* Failure classes (the campaign adds crashed and hung, which it sees from outside). */
typedef enum { PDB_RUN_SUCCESS = 0, PDB_RUN_NEVER_SWITCHED = 1, PDB_RUN_FELL = 2,
               PDB_RUN_LIMIT_CYCLE = 3, PDB_RUN_NOT_SETTLED = 4, PDB_RUN_NONFINITE = 5,
               PDB_RUN_CAUGHT_LATE = 6 } pdb_run_class_t;

typedef struct {
    int run_class;              /* pdb_run_class_t */
    long samples;               /* samples simulated (K, or fewer when non-finite) */
    double switch_time;         /* s of the first balancing step; NaN if none */
    double settling_time;       /* s from which the run stays balanced within tol; NaN if never */
    double kick_recovery;       /* s from the kick to the final catch (0: held); NaN: none */
    int catches, falls;         /* swing-up -> balancing and back */
    double max_err[2];          /* max |angle error| (q1, q2) over the steady window */
    double rms_err[2];          /* RMS angle error over the steady window */
    double p2p_err[2];          /* peak-to-peak angle error over the steady window */
    int flips[2];               /* swings across the mean over the oscillation window
                                   (the last max(hold, window) s), with a hysteresis band
                                   of max(tol / 4, peak-to-peak / 4): 2 per period */
    double chatter;             /* RMS of du over balancing steps of the steady window */
    double max_abs_u;
    int qp_iter_max;
    long status_counts[7];      /* steps per pdb_status_t */
    int glitches;               /* glitches injected (jumps, non-finite samples, dropouts, freezes) */
    int glitch_falls;           /* falls within PDB_RIG_GLITCH_WINDOW s after a single-sample
                                   glitch (a jump or a non-finite sample) */
} pdb_rig_result_t;

/* One sample as the trace sees it: the true state x_k, what the controller got,
 * what it commanded and what reached the plant over [t_k, t_k+1). With the angle
 * step, y is the estimate the controller acted on (pdb_estimate). */
typedef void (*pdb_rig_trace_fn)(void *ctx, long k, const double x[4], const double y[4],
                                 double u_cmd, double u_applied, const pdb_info_t *info);

/* 0 on a completed run (whatever its class); -1 if the spec is invalid (nothing run). */
int pdb_rig_run(const pdb_rig_spec_t *spec, pdb_rig_result_t *res, pdb_rig_trace_fn trace,
                void *ctx);
/* A one-line reason why pdb_rig_run would refuse spec, or NULL if it is valid. */
const char *pdb_rig_check(const pdb_rig_spec_t *spec);

/* The noise stream (xoshiro256** seeded by splitmix64), for bindings and tests. */
typedef struct { uint64_t s[4]; } pdb_rng_t;
void pdb_rng_seed(pdb_rng_t *r, uint64_t seed);
uint64_t pdb_rng_next(pdb_rng_t *r);
double pdb_rng_uniform(pdb_rng_t *r);   /* [0, 1), 53 bits */
double pdb_rng_normal(pdb_rng_t *r);    /* Box-Muller, one value per two uniforms */

#endif /* PDB_RIG_H */
