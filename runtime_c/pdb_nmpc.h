/*
 * pdb_nmpc.h: the nonlinear MPC of issue 20 as C99 (docs/nmpc_c.md): an SQP real-time
 * iteration on the multiple-shooting OCP of docs/nmpc.md, the C port of
 * python/pendubot/nmpc/rti.py, its QP by the Riccati interior-point method of pdb_riccati.h.
 *
 * Hand-written; reads only the generated pdb_nmpc_data.h (the OCP's constants, N) and
 * pdb_nmpc_model.h (CasADi: the RK4 shooting map and its Jacobians). No malloc, no printf:
 * every byte is in pdb_nmpc_ws_t (pdb_nmpc_ws_size() bytes, fixed by PDB_NMPC_N).
 *
 * Augmented stage state z_k = (x_k, u_{k-1}), input v_k = u_k - u_{k-1}, so the rate bounds
 * are bounds on v and z_0 = (x measured, u applied last) is known.
 *
 * Use:   pdb_nmpc_init(ws); pdb_nmpc_reset(ws, x, u_prev, &ref);    (a cold guess, prepared)
 *        each sample:  pdb_nmpc_feedback(ws, x_meas, &ref, &u, &info);   apply u at once
 *                      pdb_nmpc_prepare(ws);                             before the next sample
 * or pdb_nmpc_step (feedback, then prepare).
 *
 * Two feedbacks (PDB_NMPC_FEEDBACK, [nmpc] feedback; pdb_nmpc_set_feedback):
 *   PDB_NMPC_FEEDBACK_QP (0): the feedback solves the prepared QP for the measured z_0 (Diehl's RTI).
 *   PDB_NMPC_FEEDBACK_TANGENT (1): the advanced step (Zavala and Biegler's asNMPC on the RTI):
 *     the preparation predicts z_0 (the model from the last measurement under the torque just
 *     applied), linearizes there and solves the QP for that z_0; the feedback takes that
 *     solution corrected to first order in dz_0 = z_0 measured - predicted, by the closed-loop
 *     gains K_k of the IPM's last Riccati factorization (its barrier terms keep a bound that is
 *     active at the solution active). The measurement-to-torque work is one O(N) sweep of those
 *     gains and a check of every stage's rows, no QP. The QP is solved for the measured z_0
 *     instead (as PDB_NMPC_FEEDBACK_QP) when the first-order step leaves a row by more than
 *     1e-6 (1 + |h|) (the active set changed: a bound met, or a QP infeasible at the
 *     measurement), and when the QP changed after the preparation (new weights, another
 *     terminal weight, another reference); the torque is clipped to the rate and torque
 *     bounds. The statuses are those of the QP whose solution the torque comes from.
 */
#ifndef PDB_NMPC_H
#define PDB_NMPC_H

#include <stddef.h>

#include "pdb_nmpc_data.h"
#include "pdb_riccati.h"

/* Status of a feedback (or of the other calls). The torque written by a feedback is always
 * finite and within [PDB_NMPC_U_MIN, PDB_NMPC_U_MAX]; with a non-zero status, except
 * PDB_NMPC_QP_MAXITER, it is the fallback's: the previous plan's torque for this sample
 * (u_prev + v_0 of the shifted guess) clipped to the rate bounds around u_prev, then to the
 * torque bounds (rti.Rti.feedback's fallback). */
typedef enum {
    PDB_NMPC_OK = 0,              /* QP solved to tolerance; u = u_prev + v_0 (tangent: of the
                                     first-order step, clipped) */
    PDB_NMPC_QP_MAXITER = 1,      /* QP at its iteration cap; its iterate taken (as the Python) */
    PDB_NMPC_QP_NUMERICAL = 2,    /* QP: a pivot not positive or a non-finite iterate: fallback */
    PDB_NMPC_QP_INFEASIBLE = 3,   /* QP diverged (infeasible): fallback */
    PDB_NMPC_ERR_NONFINITE = 4,   /* x_meas or ref not finite: fallback, the guess keeps its z_0 */
    PDB_NMPC_ERR_ARG = 5,         /* NULL argument, or feedback before reset/prepare: u not written
                                     (reset: u_prev outside the torque bounds or not finite) */
    PDB_NMPC_QP_BADARG = 6        /* the QP's data not finite (e.g. a diverged guess): fallback */
} pdb_nmpc_status_t;

/* The feedback kinds (above). */
#define PDB_NMPC_FEEDBACK_QP 0
#define PDB_NMPC_FEEDBACK_TANGENT 1
#ifndef PDB_NMPC_FEEDBACK   /* pdb_nmpc_data.h defines it when [nmpc] feedback is not "qp" */
#define PDB_NMPC_FEEDBACK PDB_NMPC_FEEDBACK_QP
#endif
#if PDB_NMPC_FEEDBACK != PDB_NMPC_FEEDBACK_QP && PDB_NMPC_FEEDBACK != PDB_NMPC_FEEDBACK_TANGENT
#error "PDB_NMPC_FEEDBACK must be PDB_NMPC_FEEDBACK_QP (0) or PDB_NMPC_FEEDBACK_TANGENT (1)"
#endif

/* QPs a sample ([nmpc] sqp_iterations; pdb_nmpc_data.h defines it when not 1). 1: the RTI,
 * one Gauss-Newton step a sample. K > 1: each preparation first takes K - 1 full steps at
 * its z_0 (the QP solved with dz_0 = 0, the step added to the guess, the model linearized
 * again; ended early by a QP that fails), so the feedback's QP is the K-th; with the tangent
 * feedback this is the advanced step on an NLP solved (nearly) at the predicted state, and
 * the measurement-to-torque work is unchanged. The preparation costs about K times the RTI's. */
#ifndef PDB_NMPC_SQP_ITERATIONS
#define PDB_NMPC_SQP_ITERATIONS 1
#endif
#if PDB_NMPC_SQP_ITERATIONS < 1
#error "PDB_NMPC_SQP_ITERATIONS must be at least 1"
#endif

/* The tracked point: a state and the torque holding it (f(x, u) = 0). */
typedef struct {
    double x[PDB_NMPC_NX];
    double u;
} pdb_nmpc_ref_t;

typedef struct {
    int status;         /* pdb_nmpc_status_t */
    int qp_status;      /* pdb_ocp_qp_status_t of the QP the torque comes from (-1: none; the
                           tangent: the preparation's, or this feedback's when it solved one) */
    int qp_iterations;  /* IPM iterations */
} pdb_nmpc_info_t;

typedef struct {
    double Zb[PDB_NMPC_N + 1][PDB_NMPC_NZ];   /* the guess: z_0..z_N */
    double Vb[PDB_NMPC_N];                    /* and v_0..v_{N-1} */
    double u_prev;                            /* the torque applied last */
    pdb_nmpc_ref_t ref;                       /* the reference the QP's gradients are of */
    double P[PDB_NMPC_NX * PDB_NMPC_NX];      /* terminal weight (row-major) */
    double Qw[PDB_NMPC_NX * PDB_NMPC_NX];    /* the stage weights in use (pdb_nmpc_set_weights) */
    double Rw;
    int have_guess;                           /* reset was called */
    int prepared;                             /* the QP is built for the current guess */
    int need_last;                            /* shifted: z_N is the last interval's image */
    int feedback_kind;                        /* PDB_NMPC_FEEDBACK_QP or _TANGENT */
    int advanced;                             /* tangent: sol is the QP's for the predicted z_0 */
    int predict;                              /* tangent: the next preparation predicts z_0 */
    double z_meas[PDB_NMPC_NZ];               /* tangent: the last feedback's (x measured, u applied) */
    double tz[PDB_NMPC_N + 1][PDB_NMPC_NZ];   /* tangent: the first-order change of z ... */
    double tv[PDB_NMPC_N];                    /* ... and of v for the measurement's dz_0 */
    int sqp_steps;                            /* Gauss-Newton linearizations of the last preparation */
    pdb_ocp_qp_t qp;
    pdb_ocp_qp_sol_t sol;
    pdb_ocp_qp_work_t work;
    const double *cs_arg[PDB_NMPC_CASADI_SZ_ARG];
    double *cs_res[PDB_NMPC_CASADI_SZ_RES];
    int cs_iw[PDB_NMPC_CASADI_SZ_IW];
    double cs_w[PDB_NMPC_CASADI_SZ_W];
} pdb_nmpc_ws_t;

/* The constant parts of the QP (Hessian, row matrices), P = pdb_nmpc_P, ref = the
 * generated x_ref / u_ref; no guess yet (a feedback before a reset is PDB_NMPC_ERR_ARG).
 * PDB_NMPC_ERR_ARG also if the CasADi map's work sizes (pdb_nmpc_F_jac_work) exceed the
 * workspace's (the model and data files not generated together). */
pdb_nmpc_status_t pdb_nmpc_init(pdb_nmpc_ws_t *ws);
/* A cold guess (every stage at x with the torque held at u_prev), then prepare. ref may be
 * NULL (keep the current one). */
pdb_nmpc_status_t pdb_nmpc_reset(pdb_nmpc_ws_t *ws, const double x[PDB_NMPC_NX], double u_prev,
                                 const pdb_nmpc_ref_t *ref);
/* Preparation: (after a feedback's shift) the last node as the image of the held torque,
 * linearize the shooting map at every stage along the guess, build the QP's vectors (the
 * tangent: z_0 predicted first, the QP solved after; its status is the next feedback's);
 * PDB_NMPC_SQP_ITERATIONS - 1 full steps at z_0 before that QP (above). */
pdb_nmpc_status_t pdb_nmpc_prepare(pdb_nmpc_ws_t *ws);
/* Feedback: dz_0 = (x_meas, u_prev) - z_0 of the guess, solve the prepared QP (the tangent:
 * take the prepared solution to first order in dz_0, above), take the full step, write
 * u = u_prev + v_0 (or the fallback's), remember it as u_prev, shift the guess one sample. ref: the reference of this sample (NULL: unchanged); if it differs from the
 * prepared one, the QP's gradients are rebuilt for it here (affine in ref; P is kept: set it
 * with pdb_nmpc_set_terminal). info may be NULL. */
pdb_nmpc_status_t pdb_nmpc_feedback(pdb_nmpc_ws_t *ws, const double x_meas[PDB_NMPC_NX],
                                    const pdb_nmpc_ref_t *ref, double *u, pdb_nmpc_info_t *info);
/* feedback, then prepare (the feedback's status). */
pdb_nmpc_status_t pdb_nmpc_step(pdb_nmpc_ws_t *ws, const double x_meas[PDB_NMPC_NX],
                                const pdb_nmpc_ref_t *ref, double *u, pdb_nmpc_info_t *info);
/* The feedback kind from now on (PDB_NMPC_FEEDBACK_QP or _TANGENT; init sets
 * PDB_NMPC_FEEDBACK); a prepared QP is solved for the tangent's at the next feedback.
 * PDB_NMPC_ERR_ARG for another kind (nothing changed). */
pdb_nmpc_status_t pdb_nmpc_set_feedback(pdb_nmpc_ws_t *ws, int kind);
/* Another terminal weight (4 x 4 row-major, e.g. the DARE's at a new reference, computed
 * offline); the prepared QP is updated with it. PDB_NMPC_ERR_ARG if not finite. */
pdb_nmpc_status_t pdb_nmpc_set_terminal(pdb_nmpc_ws_t *ws, const double P[PDB_NMPC_NX * PDB_NMPC_NX]);
/* Other stage weights (Q: 4 x 4 row-major, symmetric, positive semi-definite; R > 0), e.g. a stiffer
 * pair for holding an equilibrium than for moving to it; the prepared QP is updated with
 * them (its next solve analysed anew). The terminal weight is not changed: give the one
 * that goes with them by pdb_nmpc_set_terminal. PDB_NMPC_ERR_ARG otherwise (nothing changed). */
pdb_nmpc_status_t pdb_nmpc_set_weights(pdb_nmpc_ws_t *ws, const double Q[PDB_NMPC_NX * PDB_NMPC_NX],
                                       double R);
/* The linearizations the last preparation made: 1 + the extra steps it took (at most
 * PDB_NMPC_SQP_ITERATIONS; fewer when a QP failed); 0 for ws NULL. A new reference, new
 * weights or a new terminal weight rebuild the prepared QP without steps or linearizations. */
int pdb_nmpc_sqp_steps(const pdb_nmpc_ws_t *ws);
/* The guess (after a feedback: the plan, shifted): z_0..z_N (N+1 x 5) and v_0..v_{N-1}. */
const double *pdb_nmpc_guess_z(const pdb_nmpc_ws_t *ws);
const double *pdb_nmpc_guess_v(const pdb_nmpc_ws_t *ws);
/* The last QP solution (for tests): the last feedback's; after a preparation that solved
 * one, that preparation's last (the tangent's for the predicted z_0, dz_0 = 0; with
 * PDB_NMPC_SQP_ITERATIONS > 1 and the QP feedback, its last extra step's, or the failed one
 * that ended them). */
const pdb_ocp_qp_sol_t *pdb_nmpc_qp_solution(const pdb_nmpc_ws_t *ws);
const pdb_ocp_qp_t *pdb_nmpc_qp(const pdb_nmpc_ws_t *ws);
int pdb_nmpc_horizon(void);        /* PDB_NMPC_N */
size_t pdb_nmpc_ws_size(void);     /* sizeof(pdb_nmpc_ws_t) */
const char *pdb_nmpc_status_str(int status);

#endif /* PDB_NMPC_H */
