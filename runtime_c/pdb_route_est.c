/*
 * pdb_route_est.c: the NMPC's own estimator ([nmpc.estimator], PDB_ROUTE_EST_OWN 1): the EKF of
 * runtime_c/pdb_estimator.c compiled a second time with its data taken from the generated
 * pdb_route_data.h (PDB_ROUTE_EST_*: that table's delay, noises and gate) and its functions
 * named pdb_route_est_*, so that the linear MPC's angle step keeps its [estimator] beside it in
 * one program (the regulator behind DFKI's interface flies the linear MPC's angle step and the
 * NMPC's estimator side by side). The model (pdb_est_predict) is the linear MPC's folder's:
 * pendubot_codegen/route_export._structural refuses an [nmpc.estimator] of another kind,
 * substeps or state; the kind and the state's size are checked again below. Without
 * [nmpc.estimator] the route runs pdb_estimator.c's own calls and this file holds nothing.
 */
#include "pdb_route_data.h"

#if PDB_ROUTE_EST_OWN
#define pdb_est_reset pdb_route_est_reset
#define pdb_est_measure pdb_route_est_measure
#define pdb_est_after_step pdb_route_est_after_step
#define pdb_est_size pdb_route_est_size
#define pdb_est_model_step pdb_route_est_model_step
#define pdb_est_kind pdb_route_est_kind

#include "pdb_data.h"
#include "pdb_route_data.h"

#if PDB_EST_KIND != 2 || PDB_ROUTE_EST_KIND != 2
#error "the NMPC's own estimator is a second EKF beside the linear MPC's"
#endif
#if PDB_ROUTE_EST_N != PDB_EST_N
#error "PDB_ROUTE_EST_N: the route's estimator must have the linear MPC's state"
#endif

#undef PDB_EST_DELAY
#define PDB_EST_DELAY PDB_ROUTE_EST_DELAY
#undef PDB_EST_GATE
#define PDB_EST_GATE PDB_ROUTE_EST_GATE
#undef PDB_EST_GATE_MAX_MISSING
#define PDB_EST_GATE_MAX_MISSING PDB_ROUTE_EST_GATE_MAX_MISSING
#undef PDB_EST_GATE_MARGIN
#define PDB_EST_GATE_MARGIN PDB_ROUTE_EST_GATE_MARGIN
#undef PDB_EST_ANGLE_RANGE
#define PDB_EST_ANGLE_RANGE PDB_ROUTE_EST_ANGLE_RANGE
#define PDB_EST_Q PDB_ROUTE_EST_Q
#define PDB_EST_R PDB_ROUTE_EST_R
#define PDB_EST_P0 PDB_ROUTE_EST_P0
#define PDB_EST_GATE_RATE PDB_ROUTE_EST_GATE_RATE

#include "pdb_estimator.c"

#else
typedef int pdb_route_est_none;   /* (ISO C: a translation unit declares something) */
#endif
