/*
 * pdb_estimator.h: the angle step's state estimate from the two measured angles.
 *
 * PDB_EST_KIND (generated from [estimator] kind): 0 "difference" (rates by backward
 * difference over the samples since the last finite pair), 1 "kf" (that in swing-up;
 * a stationary Kalman filter on the linearized model, PDB_KF_*, in balancing), 2 "ekf"
 * (an extended Kalman filter on the generated model step pdb_est_predict, both
 * modes; with PDB_EST_N = 5 its state has a torque disturbance d, the model stepping
 * with u + d; with PDB_EST_COULOMB also minus the arm's Coulomb friction at e->coulomb,
 * held over the sample). With PDB_EST_DELAY = d (0 .. PDB_EST_DELAY_MAX) the angles of step k
 * are of instant k-d: the filter (ekf; kf while it filters) holds its estimate and
 * covariance at the measured instant, updates there and predicts one sample with
 * u(k-d); the controller gets that estimate carried on to instant k through the d-1
 * torques applied since, u(k-d+1) .. u(k-1) (the model's step only; the EKF's with
 * u + d and its friction), taken from a ring of the last PDB_EST_DELAY_MAX u_prev. PDB_EST_KIND 3 "mhe":
 * the moving-horizon estimator of pdb_mhe.h on the same model step and state, in the
 * EKF's place (its start, update and prediction; delay, gate and branch as the EKF's). The difference
 * estimate (PDB_EST_KIND 0, and 1 in swing-up) is that of the measured instant. Innovations are
 * wrapped and the estimate follows the measurement's branch, so multi-turn and
 * wrapped encoders both work. No malloc, fixed work; all state in pdb_est_t.
 *
 * The plausibility gate (PDB_EST_GATE, [estimator] gate): a pair that no physical
 * motion explains - an angle non-finite, beyond +-PDB_EST_ANGLE_RANGE, or farther
 * (wrapped) from the expectation than PDB_EST_GATE_RATE[i] x PDB_T + PDB_EST_GATE_MARGIN
 * - is a missing sample: the estimate is
 * predicted through it (the expectation: the filter's prediction, or for differences
 * the last accepted angle moved on at its rate). Up to PDB_EST_GATE_MAX_MISSING in a
 * row the controller gets the prediction; beyond, a non-finite state (the safe path),
 * and the next finite pair in range is taken, the estimate restarting from it if it
 * is still a jump. Without the gate a non-finite pair is a non-finite state at once.
 */
#ifndef PDB_ESTIMATOR_H
#define PDB_ESTIMATOR_H

#include <stddef.h>

#include "pdb_mhe.h"   /* PDB_EST_KIND 3: the MHE's window (and pdb_data.h) */

/* The largest PDB_EST_DELAY, samples: the ring of past torques (pendubot_codegen's
 * config.ESTIMATOR_DELAY_MAX, which the configuration is checked against). */
#define PDB_EST_DELAY_MAX 4

typedef struct {
    int seen;            /* a finite angle pair has been measured since the reset */
    int gap;             /* missing samples since the last accepted pair */
    int missing;         /* missing samples in a row, this step's included (0: used) */
    int filtering;       /* the filter holds an estimate */
    double q_prev[2];
    double rate[2];
    double xd[4];        /* the difference estimate of this step */
    double x[4];         /* the filter's estimate */
    double d;            /* ekf with PDB_EST_N = 5: the torque disturbance estimate (N m) */
    double coulomb;      /* the arm's Coulomb friction the EKF's model steps with (N m; set
                          * by the controller before each pdb_est_measure: with
                          * PDB_EST_COULOMB_WIDTH, its compensation's estimate) */
    double P[25];        /* the covariance (ekf) of (x, d), PDB_EST_N x PDB_EST_N row-major */
    double x_hat[4];     /* what the controller got at the last angle step */
    double u_hist[PDB_EST_DELAY_MAX];   /* ring of the torques u_prev of the last steps */
    int u_head;          /* where the next one goes */
#if PDB_EST_KIND == 3
    pdb_mhe_t mhe;       /* the MHE's window, in the EKF's place (x, d: its last node) */
#endif
} pdb_est_t;

void pdb_est_reset(pdb_est_t *e);
/* Before the controller runs: x_hat receives the state it gets (non-finite when the
 * angles are missing and not bridged). u_prev: the torque applied over the last sample.
 * e->missing then says how many samples in a row were missing (0: this one was used). */
void pdb_est_measure(pdb_est_t *e, const double q[2], double u_prev, double x_hat[4]);
/* After it ran with torque u in mode: with PDB_EST_DELAY 0, predict to the next instant
 * (with a delay the filter stays at its delayed instant); for the kf, start (predicting
 * it one sample) or stop the filter with the mode. u_prev: u(k-1), in the ring already. */
void pdb_est_after_step(pdb_est_t *e, double u, int mode, double u_prev);
/* sizeof(pdb_est_t): for bindings that hold one (python/pendubot/nmpc/route_controller.py). */
size_t pdb_est_size(void);
/* The estimator's model step (the generated pdb_est_predict, its work arrays here): from x
 * under the total torque u, xn and the Jacobians F = d xn / d x (row-major), G = d xn / d u.
 * Shared by the EKF and the MHE (pdb_mhe.c). */
void pdb_est_model_step(const double x[4], double u, double xn[4], double F[16], double G[4]);
/* PDB_EST_KIND (0 difference, 1 kf, 2 ekf, 3 mhe): with kind 3 pdb_est_t ends in the MHE's
 * window, after the fields the other kinds have (a binding may read those alone). */
int pdb_est_kind(void);

#endif /* PDB_ESTIMATOR_H */
