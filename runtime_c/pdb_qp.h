/*
 * pdb_qp.h: the balancing QP solver behind one interface, whichever backend the
 * generated folder was made for (PDB_QP_BACKEND_DAQP, PDB_QP_BACKEND_OSQP, or
 * PDB_QP_BACKEND_RICCATI: pdb_qp_riccati.c, cold every solve, docs/qp_riccati.md):
 *
 *     min s f'f  s.t.  l <= AQP f <= u        (Algorithm 1, S = s I)
 *
 * Each solve changes only l and u; the matrices are generated constants. The
 * solver state (one per program, like OSQP's generated workspace) is warm-started
 * from the previous solve until pdb_qp_reset.
 */
#ifndef PDB_QP_H
#define PDB_QP_H

#include "pdb_data.h"

typedef enum {
    PDB_QP_SOLVED = 0,
    PDB_QP_MAXITER = 1,     /* the iteration cap was reached */
    PDB_QP_INFEASIBLE = 2,  /* the solver proved the rows infeasible */
    PDB_QP_FAILED = 3,      /* any other outcome (cycling, setup error) */
    PDB_QP_NONFINITE = 4    /* the solution holds a non-finite value */
} pdb_qp_status_t;

/* Cold start: the next solve forgets the previous active set / iterates. */
void pdb_qp_reset(void);
/* The problem moved on by one sample since the last solve: warm-start the next
 * solve from the last solution shifted by one (where the backend can). */
void pdb_qp_shift(void);
/* Solve with bounds l, u (PDB_N_ROWS each); f (PDB_N) receives the solution when
 * PDB_QP_SOLVED and is not written otherwise; *iterations receives the
 * iterations used. */
pdb_qp_status_t pdb_qp_solve(const double *l, const double *u, double *f, int *iterations);
/* The iteration cap; returns 0, or -1 (and changes nothing) if max_iter < 1. */
int pdb_qp_set_max_iter(int max_iter);
/* "daqp", "osqp" or "riccati" */
const char *pdb_qp_backend(void);

#endif /* PDB_QP_H */
