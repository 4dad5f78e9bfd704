/*
 * pdb_controller.h: the pendubot controller (swing-up, supervisor, balancing MPC).
 *
 * Hand-written C99 that reads only the generated headers (pdb_data.h, pdb_model.h,
 * the QP solver's, pdb_qp.h). No malloc, no printf; all state is in pdb_ws_t and
 * in the QP solver's static workspace (one per program).
 */
#ifndef PDB_CONTROLLER_H
#define PDB_CONTROLLER_H

#include <stddef.h>

#include "pdb_data.h"
#include "pdb_estimator.h"

/* Step status. The torque is always finite and within the torque bounds (and, in
 * balancing, the rate bounds); a non-zero status says which fallback produced it. */
typedef enum {
    PDB_OK = 0,                 /* the law of the current mode, as designed */
    PDB_ERR_NONFINITE = 1,      /* measurement not finite: torque ramped toward 0 at the rate bound */
    PDB_ERR_QP_MAXITER = 2,     /* QP hit its iteration cap: fallback */
    PDB_ERR_QP_INFEASIBLE = 3,  /* QP found infeasible: fallback */
    PDB_ERR_QP_NONFINITE = 4,   /* QP returned a non-finite value: fallback */
    PDB_ERR_QP_FAILED = 5,      /* any other solver outcome: fallback */
    PDB_ERR_ARG = 6             /* a NULL argument or an invalid value; nothing was done */
} pdb_status_t;

/* The supervisor's modes. BRAKE exists with PDB_RECOVERY only: the energy law ran
 * PDB_REC_ENERGY_STEPS without a catch, or the pendulum spins (its energy above the
 * law's aim by PDB_REC_BRAKE_ENERGY); an arm PD toward hanging drains the energy
 * until the rest box, where the swing-up starts again from its known phase. */
typedef enum { PDB_MODE_SWINGUP = 0, PDB_MODE_BALANCING = 1, PDB_MODE_BRAKE = 2 } pdb_mode_t;

/* Fallbacks, in the order they are tried after a failed QP. */
typedef enum {
    PDB_FALLBACK_NONE = 0,
    PDB_FALLBACK_SHIFTED_TAIL = 1,  /* last good perturbations shifted by one, if still feasible */
    PDB_FALLBACK_SATURATED_LQ = 2,  /* u = K x clipped to the torque and rate bounds */
    PDB_FALLBACK_HOLD_RAMP = 3      /* (non-finite input) previous torque moved toward 0 */
} pdb_fallback_t;

typedef struct {
    int mode;        /* pdb_mode_t */
    int status;      /* pdb_status_t */
    int iterations;  /* QP iterations (0 for swing-up and for the f = 0 shortcut) */
    int shortcut;    /* 1 when f = 0 was feasible and returned without iterating */
    int fallback;    /* pdb_fallback_t */
    int rejected;    /* pdb_step_angles: angle samples missing in a row (non-finite or
                        refused by the plausibility gate), this one included; 0 when
                        this step's angles were used, and always 0 from pdb_step */
} pdb_info_t;

typedef struct {
    int mode;
    double u_prev;                /* torque applied at the previous step */
    double eps;                   /* integrator of q1 - q1* */
    double f_prev[PDB_N];         /* last accepted perturbation sequence */
    double x[PDB_N_STATE];        /* deviation state of this step */
    double l[PDB_N_ROWS];         /* QP bounds of this step */
    double u[PDB_N_ROWS];
    double f_qp[PDB_N];           /* the QP's solution of this step */
    int qp_warm;                  /* the QP was solved at the previous step */
    pdb_est_t est;                /* the angle step's estimator (pdb_estimator.h) */
    double sw_surplus;            /* regulated swing-up: the learnt energy surplus (J) */
    double sw_w_prev;             /* its last swing-up step's pendulum rate dq1 + dq2 */
    double sw_d_prev;             /* and signed deflection from upright */
    int sw_valid;                 /* those two are from the previous step */
    int plan_k;                   /* planned swing-up: this step's plan sample (-1: off the plan) */
    int plan_rung;                /* and its plan, the ladder's rung in ascending order of
                                     pendulum friction (the main one: PDB_PLAN_MAIN_RUNG, where a
                                     reset puts it; kept across falls and hand-overs) */
    long sw_steps;                /* recovery: energy-law steps since the law took over */
    double comp_d;                /* compensation: the disturbance observer's torque estimate */
    double comp_e_prev[4];        /* and the last balancing step's deviation */
    int comp_valid;               /* comp_e_prev is from the previous step */
    double comp_coulomb;          /* the arm's Coulomb friction estimate (kept across hand-overs) */
    double comp_fit_offset;       /* and its fit's own offset */
    double comp_intent;           /* the balancing law's torque the feedforward's sign acts on */
} pdb_ws_t;

pdb_status_t pdb_init(pdb_ws_t *ws);
/* Everything back to its start, the arm's Coulomb estimate too (to the configured
 * PDB_COMP_COULOMB1): a reset is for another rig or a fresh start. */
pdb_status_t pdb_reset(pdb_ws_t *ws);
/* y = measured (q1, dq1, q2, dq2); *u receives the torque to apply. */
pdb_status_t pdb_step(pdb_ws_t *ws, const double y[4], double *u, pdb_info_t *info);
/* q = the two measured angles (q1, q2) in rad (multi-turn or wrapped): the
 * configured estimator (PDB_EST_KIND) makes the state, then pdb_step runs on it.
 * A pair the plausibility gate refuses (PDB_EST_GATE: non-finite, out of range, or
 * a jump no motion explains; pdb_estimator.h) is a missing sample: the step runs on
 * the estimator's prediction, up to PDB_EST_GATE_MAX_MISSING in a row
 * (info->rejected counts them); beyond (or without the gate, at a non-finite pair):
 * PDB_ERR_NONFINITE and its ramp, as pdb_step; the filter predicts on. Use one of
 * the two steps per workspace, not both. */
pdb_status_t pdb_step_angles(pdb_ws_t *ws, const double q[2], double *u, pdb_info_t *info);
/* The state the last pdb_step_angles handed to pdb_step (4 values; NaN before the first). */
const double *pdb_estimate(const pdb_ws_t *ws);
/* Bumpless transfer: start from a known mode, last applied torque u_prev and
 * integrator eps (e.g. when taking over from another controller). PDB_ERR_ARG,
 * and nothing changed, if ws is NULL, mode unknown (BRAKE only with PDB_RECOVERY), u_prev outside the torque
 * bounds or either value not finite. With mode BALANCING the next step keeps eps;
 * with SWINGUP, entering balancing resets it as at every hand-over. The observer's
 * estimate starts again from 0 (as at a hand-over); the arm's Coulomb estimate,
 * the rig's, is kept (as over a hand-over, a fall or a non-finite sample). */
pdb_status_t pdb_set_history(pdb_ws_t *ws, int mode, double u_prev, double eps);
/* The perturbation sequence f behind the last balancing torque (PDB_N values):
 * the QP solution, zeros after the f = 0 shortcut, or the fallback's sequence. */
const double *pdb_perturbations(const pdb_ws_t *ws);
int pdb_n_perturbations(void);   /* PDB_N, for bindings */
/* The planned swing-up's rung, the plan the next swing-up from the start box tracks: the
 * ladder in ascending order of pendulum friction (swingup.plan.alternates with the main
 * plan in its place, PDB_PLAN_MAIN_RUNG when it has alternates, else 0); -1 if ws is NULL. */
int pdb_plan_rung(const pdb_ws_t *ws);
/* The QP's iteration cap (tests use a tiny one); returns PDB_ERR_ARG if < 1. */
pdb_status_t pdb_set_max_iter(int max_iter);
const char *pdb_status_str(int status);
size_t pdb_ws_size(void);
const char *pdb_design_hash(void);
const char *pdb_qp_backend(void);   /* "daqp" or "osqp" (pdb_qp.h) */

#endif /* PDB_CONTROLLER_H */
