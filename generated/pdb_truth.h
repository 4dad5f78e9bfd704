/*
 * pdb_truth.h: the simulated rig's plant of pdb_plant.c (campaigns). Generated: do not edit.
 * Configuration: paper.toml
 *
 * pdb_truth_f(x, u, p) and pdb_truth_rk4(x, u, p, h) (20 RK4 substeps over h,
 * u held) are eqs. (4)-(5) with joint friction b_i dq_i + c_i tanh(dq_i / width); the
 * parameters are an input, so one build serves every drawn rig. This plant is the
 * simulation's, never the controller's: the controller library does not link it.
 */
#ifndef PDB_TRUTH_H
#define PDB_TRUTH_H

#define PDB_TRUTH_NP 14
#define PDB_TRUTH_P_M1 0
#define PDB_TRUTH_P_L1 1
#define PDB_TRUTH_P_LC1 2
#define PDB_TRUTH_P_I1 3
#define PDB_TRUTH_P_B1 4
#define PDB_TRUTH_P_M2 5
#define PDB_TRUTH_P_L2 6
#define PDB_TRUTH_P_LC2 7
#define PDB_TRUTH_P_I2 8
#define PDB_TRUTH_P_B2 9
#define PDB_TRUTH_P_G 10
#define PDB_TRUTH_P_COULOMB1 11
#define PDB_TRUTH_P_COULOMB2 12
#define PDB_TRUTH_P_COULOMB_WIDTH 13

/* Work-array sizes of the generated plant functions (pdb_plant.c) */
#define PDB_TRUTH_F_SZ_ARG 3
#define PDB_TRUTH_F_SZ_RES 1
#define PDB_TRUTH_F_SZ_IW 0
#define PDB_TRUTH_F_SZ_W 22
#define PDB_TRUTH_RK4_SZ_ARG 7
#define PDB_TRUTH_RK4_SZ_RES 2
#define PDB_TRUTH_RK4_SZ_IW 0
#define PDB_TRUTH_RK4_SZ_W 56

#endif /* PDB_TRUTH_H */
