/*
 * pdb_route.h: the route supervisor as C99 (docs/nmpc_c.md, "The route supervisor"), the C
 * port of python/pendubot/nmpc/route_controller.py's RouteController on a route (its
 * lmpc_until = "leg_end") with nmpc/route.py's leg logic (Sequencer) and weight switch
 * (HoldSwitch): from the two measured angles to the torque, moving the pendubot from
 * equilibrium to equilibrium leg by leg.
 *
 * One sample: the estimator (pdb_estimator.h, the linear MPC's folder's: the route's own
 * instance) turns the angles into a state; the leg logic ends a leg whose dwell is over and
 * starts the next at the turns nearest that state; the linear MPC (pdb_controller.h, its
 * full-state step pdb_step on the estimate) flies the leg PDB_ROUTE_LMPC_START ->
 * PDB_ROUTE_LMPC_TARGET ([nmpc] swing_up = "lmpc": its planned swing-up and balancing), the
 * NMPC (pdb_nmpc.h) every other leg, every PDB_ROUTE_EVERY samples with the torque held in
 * between. Near the leg's equilibrium the estimator's torque disturbance, low-passed, is taken
 * off the NMPC's torque (offset-free holding).
 *
 * Hand-written; reads the generated pdb_route_data.h (the equilibria, the terminal weights of
 * each for the transfer's and the hold's stage weights, the supervisor's constants). No
 * malloc, no printf: every byte is in pdb_route_t (pdb_route_size() bytes). It uses the
 * linear MPC's QP solver, whose workspace is one per program: one pdb_route_t per program.
 *
 * Use:   pdb_route_init(r); pdb_route_set(r, &spec);      (the route: legs, dwells, tolerances)
 *        per run:     pdb_route_reset(r);
 *        each sample: pdb_route_step_angles(r, q, &out);  apply out.u at once
 *        pdb_route_done(r): the route has ended (complete or a leg timed out); the NMPC goes on
 *        holding the last leg's reference for as long as it is called.
 */
#ifndef PDB_ROUTE_H
#define PDB_ROUTE_H

#include <stddef.h>
#include <stdint.h>

#include "pdb_controller.h"
#include "pdb_nmpc.h"
#include "pdb_route_data.h"

/* Legs a route may have (equilibria in it: one more). */
#define PDB_ROUTE_LEGS_MAX 8

/* Return codes of the calls (not of a sample's torque: out.status says that one). */
typedef enum {
    PDB_ROUTE_OK = 0,
    PDB_ROUTE_ERR_ARG = 1,    /* a NULL argument, or a route or value out of its range (below);
                                 nothing was changed */
    PDB_ROUTE_ERR_INIT = 2,   /* pdb_init or pdb_nmpc_init failed (the folder's files not
                                 generated together; then every later call returns it), a
                                 reset before pdb_route_set, or a step or set_history before
                                 pdb_route_reset; nothing was done */
    PDB_ROUTE_ERR_REFUSED = 3 /* a controller refused a start or a weight (pdb_nmpc_reset,
                                 _set_weights, _set_terminal, pdb_set_history: a state or
                                 reference not finite); that sample's torque is the no-state
                                 ramp's (out is written) */
} pdb_route_status_t;

/* Where a sample's torque came from (out.source), and the codes out.status takes beside the
 * two controllers' own (pdb_status_t from the linear MPC, pdb_nmpc_status_t from the NMPC). */
typedef enum {
    PDB_ROUTE_SRC_LMPC = 0,       /* the linear MPC's leg: out.status is its pdb_status_t */
    PDB_ROUTE_SRC_NMPC = 1,       /* the NMPC's sample: out.status its pdb_nmpc_status_t */
    PDB_ROUTE_SRC_NO_STATE = 2,   /* no state (the estimator's angles missing, not bridged),
                                     or PDB_ROUTE_ERR_REFUSED: the torque toward 0 at the rate
                                     bound, the NMPC cold after */
    PDB_ROUTE_SRC_SPIN = 3,       /* a rate above PDB_ROUTE_SPIN_RATE: the arm braked */
    PDB_ROUTE_SRC_HELD = 4        /* the NMPC's torque held between its samples (status 0) */
} pdb_route_source_t;
#define PDB_ROUTE_STATUS_NO_STATE 100   /* out.status of PDB_ROUTE_SRC_NO_STATE */
#define PDB_ROUTE_STATUS_SPIN 101       /* out.status of PDB_ROUTE_SRC_SPIN */

/* The route's state (pdb_route_state). */
typedef enum { PDB_ROUTE_RUNNING = 0, PDB_ROUTE_COMPLETE = 1, PDB_ROUTE_TIMEOUT = 2 } pdb_route_state_t;

/* A route (nmpc/route.py's RouteSpec): legs[0..n_legs] equilibrium indices (the order of
 * PDB_ROUTE_EQ_X; the first the start, no two in a row the same but in a route of one leg,
 * the regulator's below; entries past n_legs are not read), the dwell of each leg (s,
 * 0..600), settle (s, 0..60), tol_angle (rad, 1e-6..pi) and tol_rate (rad/s, 1e-6..100) of
 * reached, leg_timeout (s, 0.01..3600). The controller asks PDB_ROUTE_MARGIN of the
 * tolerances of its estimate before it calls a leg reached (those must be 1e-6 or more too,
 * as the Python's Sequencer checks).
 * The regulator (nmpc/route_controller.regulator, behind DFKI's interface): one leg from an
 * equilibrium to itself, dwell 600 s and leg_timeout 3600 s, restart_bad_guess 1: it brings
 * the pendubot to that equilibrium from any state and holds it; after the leg's end the NMPC
 * goes on holding. restart_bad_guess (0 or 1): 1, a QP whose data was not finite
 * (PDB_NMPC_QP_BADARG: the guess diverged) restarts the NMPC cold at its next sample instead
 * of after PDB_ROUTE_RESTART_AFTER failed samples in a row (a diverged guess gives no better
 * QP the next sample); 0, a route's rule. lmpc_until_brake (0 or 1; 1 only in a regulator at
 * PDB_ROUTE_LMPC_TARGET, with [nmpc] swing_up = "lmpc"): the linear MPC flies from the reset
 * on its own angle step (pdb_step_angles, its own [estimator]; the full-state step pdb_step in
 * pdb_route_step) until its first sample in PDB_MODE_BRAKE (its plan lost, a fall, a state
 * off the plan), whose torque is not applied; the NMPC from that sample on, cold, until the
 * next reset, on the lost weights (PDB_ROUTE_LOST: [nmpc] lost_Q, lost_R) when the linear MPC
 * had flown at least one sample; the route's estimator follows every torque applied meanwhile
 * (route_controller.py's lmpc_until = "brake"). 0: a route's (the linear MPC's leg
 * PDB_ROUTE_LMPC_START -> PDB_ROUTE_LMPC_TARGET to its end, on the route's estimate). */
typedef struct {
    int n_legs;
    int legs[PDB_ROUTE_LEGS_MAX + 1];
    double dwell[PDB_ROUTE_LEGS_MAX];
    double settle;
    double tol_angle;
    double tol_rate;
    double leg_timeout;
    int restart_bad_guess;
    int lmpc_until_brake;
} pdb_route_spec_t;

/* One leg's events, in samples since the reset (-1: not (yet)). */
typedef struct {
    int target;          /* equilibrium index */
    double ref_x[4];     /* its reference: the equilibrium at the turns nearest the state */
    double ref_u;
    int64_t k_start;
    int64_t k_reached;
    int64_t k_end;
} pdb_route_leg_t;

typedef struct {
    double u;           /* N m: finite, within the NMPC's torque bounds on its legs */
    int leg;            /* the leg index (-1 before the first state) */
    int source;         /* pdb_route_source_t */
    int status;         /* the source's status (above) */
    int iterations;     /* the linear MPC's QP iterations (0 otherwise) */
} pdb_route_out_t;

typedef struct {
    pdb_route_spec_t spec;      /* the run's, tolerances at PDB_ROUTE_MARGIN */
    pdb_route_spec_t next;      /* as set: the next reset's */
    int initialized;            /* pdb_route_init succeeded */
    int have_spec;              /* next holds a route */
    int ready;                  /* reset since init: a run is on */
    int64_t settle_n, timeout_n;   /* in samples */
    /* the leg logic (Sequencer) */
    int state;                  /* pdb_route_state_t */
    int n_started;              /* legs started */
    pdb_route_leg_t legs[PDB_ROUTE_LEGS_MAX];
    int64_t inside;             /* samples in a row within the tolerances */
    int recentred;              /* references moved by whole turns after a spin */
    int64_t ref_version;        /* +1 at each change of the tracked reference */
    /* the weight switch (HoldSwitch) */
    int hold_leg;               /* the leg on the hold weights, -1: none */
    int hold_switches;
    int weights;                /* 0: the transfer's (the OCP's), 1: the hold's, 2: the lost */
    int64_t term_version;       /* the reference (ref_version) the terminal weight is for */
    /* the controller */
    double u, u_nmpc;           /* the torque applied last; the NMPC's own (its u_prev) */
    double d_f;                 /* the low-passed disturbance estimate */
    int64_t k, k0;              /* this sample; the sample the NMPC was (re)started at */
    int fresh;                  /* the NMPC starts cold at its next sample */
    int nmpc_fails;             /* NMPC samples in a row whose QP failed (kept across resets,
                                   as the NMPC's own; a cold start zeroes it) */
    int nmpc_status;            /* the last NMPC sample's pdb_nmpc_status_t (kept likewise) */
    int lmpc_on;                /* the linear MPC flying its leg */
    int lmpc_done;              /* lmpc_until_brake: it braked, the NMPC's until the reset */
    int lost_due;               /* the NMPC's next cold start takes the lost weights */
    int lost_on;                /* the NMPC on the lost weights (the reset restores the OCP's) */
    int64_t restarts, qp_failures, no_state, spins, lmpc_samples, diverged_guesses;
    int64_t lost_takeovers;     /* take-overs on the lost weights */
    double x_hat[4];            /* the estimate of the last angle step */
    pdb_est_t est;              /* the route's estimator (pdb_route_est_*) */
    pdb_ws_t lmpc;              /* the linear MPC */
    pdb_nmpc_ws_t nmpc;         /* the NMPC */
} pdb_route_t;

/* Both controllers' constants (pdb_init, pdb_nmpc_init), no route yet. */
pdb_route_status_t pdb_route_init(pdb_route_t *r);
/* The route from the next reset on (a run in progress keeps its own); PDB_ROUTE_ERR_ARG
 * (nothing changed) for a value out of the ranges above. */
pdb_route_status_t pdb_route_set(pdb_route_t *r, const pdb_route_spec_t *spec);
/* A new run: the route from its first leg, the estimator empty, the torque 0, the NMPC on the
 * transfer's weights (cold at its first sample). PDB_ROUTE_ERR_INIT before pdb_route_set. */
pdb_route_status_t pdb_route_reset(pdb_route_t *r);
/* The torque applied last (a run that starts from a known torque, after the reset); finite. */
pdb_route_status_t pdb_route_set_history(pdb_route_t *r, double u_prev);
/* One sample from the two measured angles (rad; non-finite: missing). */
pdb_route_status_t pdb_route_step_angles(pdb_route_t *r, const double q[2], pdb_route_out_t *out);
/* One sample from a full state (the estimator not run: a simulation's exact state). */
pdb_route_status_t pdb_route_step(pdb_route_t *r, const double x[4], pdb_route_out_t *out);
/* pdb_route_state_t (0 while the route runs). */
int pdb_route_state(const pdb_route_t *r);
int pdb_route_done(const pdb_route_t *r);
/* The estimate of the last angle step (4). */
const double *pdb_route_estimate(const pdb_route_t *r);
size_t pdb_route_size(void);
/* For bindings that read the fields up to x_hat: their extent (offsetof x_hat + its size),
 * and PDB_ROUTE_LEGS_MAX. */
size_t pdb_route_head_size(void);
int pdb_route_legs_max(void);
/* The offsets of pdb_route_t's fields up to x_hat in their order, then of spec's fields and of
 * legs[0]'s, into out[0..n-1]: how many there are (a binding compares them with its own
 * layout; more than n: only n written). */
int pdb_route_head_offsets(size_t *out, int n);

/* The NMPC's own estimator ([nmpc.estimator], PDB_ROUTE_EST_OWN): pdb_estimator.h's calls on
 * pdb_route_data.h's PDB_ROUTE_EST_* data (runtime_c/pdb_route_est.c); without it the route
 * runs pdb_estimator.h's own calls on an instance of its own. */
void pdb_route_est_reset(pdb_est_t *e);
void pdb_route_est_measure(pdb_est_t *e, const double q[2], double u_prev, double x_hat[4]);
void pdb_route_est_after_step(pdb_est_t *e, double u, int mode, double u_prev);
const char *pdb_route_status_str(int status);

#endif /* PDB_ROUTE_H */
