/*
 * pdb_mhe.h: the moving-horizon estimator of [estimator] kind = "mhe" (PDB_EST_KIND 3),
 * the EKF's replacement inside the angle step (pdb_estimator.c calls it where the EKF
 * starts, updates and predicts). Its Python reference is
 * python/pendubot/reference/mhe.py, operation for operation; the formulation is in
 * docs/estimator.md.
 *
 * The window: nodes z_0 .. z_len (len <= PDB_EST_MHE_M intervals; z = (q1, dq1, q2, dq2)
 * and, with PDB_EST_N = 5, the torque disturbance d), the torques between them, the
 * measured angles at each node (or none: a missing sample), and the arrival cost
 * (zbar, P) of z_0. Each measurement runs PDB_EST_MHE_ITER Gauss-Newton iterations of the
 * window's least squares (a Kalman filter forward, a Rauch-Tung-Striebel pass back),
 * the rates' process noise variances Huber-reweighted (PDB_EST_MHE_HUBER stds, 0: none);
 * a prediction appends a node f(z_len, u) and, the window full, moves its first node
 * into the arrival cost by the EKF's update and prediction.
 *
 * C99, no malloc, fixed work (O(PDB_EST_MHE_M PDB_EST_N^3) a sample); the window lives in
 * pdb_mhe_t, the recursion's scratch and CasADi's work array are static (one estimator a
 * program, as the EKF's).
 */
#ifndef PDB_MHE_H
#define PDB_MHE_H

#include "pdb_data.h"

/* The largest window, intervals (pendubot_codegen's config.MHE_WINDOW_MAX). */
#define PDB_MHE_WINDOW_MAX 50

#if PDB_EST_KIND == 3

#if PDB_EST_MHE_M < 1 || PDB_EST_MHE_M > PDB_MHE_WINDOW_MAX
#error "PDB_EST_MHE_M must be within [1, PDB_MHE_WINDOW_MAX] intervals"
#endif

#define PDB_MHE_NODES (PDB_EST_MHE_M + 1)

typedef enum {
    PDB_MHE_OK = 0,
    PDB_MHE_ERR_NOT_PD = 1,      /* a predicted covariance lost positive definiteness: step not taken */
    PDB_MHE_ERR_NONFINITE = 2    /* the step or the model was not finite: step not taken */
} pdb_mhe_status_t;

typedef struct {
    int len;                                  /* intervals in the window (len + 1 nodes) */
    int status;                               /* the last iteration's pdb_mhe_status_t */
    double X[PDB_MHE_NODES * PDB_EST_N];      /* the nodes, node by node */
    double U[PDB_EST_MHE_M];                  /* the torques between them */
    double Y[PDB_MHE_NODES * 2];              /* the angles measured at each node */
    int has_y[PDB_MHE_NODES];                 /* 0: a missing sample */
    double zbar[PDB_EST_N];                   /* the arrival cost's mean of z_0 ... */
    double P[PDB_EST_N * PDB_EST_N];          /* ... and covariance, row-major */
} pdb_mhe_t;

/* A window of one node z (its measurement in z already) and the arrival cost (z, P0),
 * P0 diagonal (PDB_EST_P0). */
void pdb_mhe_start(pdb_mhe_t *m, const double z[PDB_EST_N], const double p0_diag[PDB_EST_N]);
/* The last node's angles y (NULL: a missing sample), then the iterations; the window
 * moved by whole turns onto the measurement's branch. */
pdb_mhe_status_t pdb_mhe_measure(pdb_mhe_t *m, const double *y);
/* A new node f(z_len, u); beyond PDB_EST_MHE_M intervals the first leaves the window. */
pdb_mhe_status_t pdb_mhe_predict(pdb_mhe_t *m, double u);
/* The window's last node (the estimate). */
const double *pdb_mhe_z(const pdb_mhe_t *m);

#endif /* PDB_EST_KIND == 3 */

#endif /* PDB_MHE_H */
