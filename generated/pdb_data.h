/*
 * pdb_data.h: controller data of one pendubot design. Generated: do not edit.
 * Configuration: paper.toml
 * Design hash:   90ff0c03e6b4bdeb00a9ccb38e2a027d340929e3253a656df0e60961b0991141
 * QP backend: daqp
 * Tools: casadi 3.8.2, daqp 0.11.0, jinja2 3.1.6, numpy 2.4.6, scipy 1.17.1
 *
 * Deviation state x = (q1 - q1*, dq1, q2 - q2*, dq2, eps), angles wrapped; u = K x + f0.
 * QP rows: [0, N) amplitude, [N, N + N_RATE) rate, then N_TERMINAL terminal rows;
 * bounds l = LO - LX x - LU u_prev, u = HI - LX x - LU u_prev; matrices row-major.
 */
#ifndef PDB_DATA_H
#define PDB_DATA_H

#define PDB_DESIGN_HASH "90ff0c03e6b4bdeb00a9ccb38e2a027d340929e3253a656df0e60961b0991141"
#define PDB_TASK "mid"
#define PDB_N_STATE 5
#define PDB_N 100
#define PDB_N_ROWS 206
#define PDB_N_RATE 101
#define PDB_N_TERMINAL 5
#define PDB_INTEGRAL 1
#define PDB_T (0.01)
#define PDB_U_MIN (-1.0)
#define PDB_U_MAX (1.0)
#define PDB_DU_MIN (-0.5)
#define PDB_DU_MAX (0.5)
#define PDB_S (16.48594397556713)
#define PDB_Q1_REF (-1.5707963267948966)
#define PDB_Q2_REF (3.141592653589793)
#define PDB_PEND_REF (1.5707963267948966)
#define PDB_PEND_E_REF (0.0)
#define PDB_E_TOTAL_REF (-0.44000793000000005)
#define PDB_START_Q1 (-1.5707963267948966)
#define PDB_START_Q2 (0.0)
#define PDB_INTEGRAL_LIMIT (100.0)
#define PDB_SW_KS (10.0)
#define PDB_SW_E_TARGET (0.05)
#define PDB_SW_USAT (1.0)
#define PDB_SW_ARM_LIMIT (1.2)
#define PDB_SW_ARM_GAIN (2.0)
#define PDB_SW_ARM_KP (0.3)
#define PDB_SW_ARM_KD (0.05)
#define PDB_SW_KPUMP (0.0)
#define PDB_SW_APPROACH (0.0)
#define PDB_SW_APPROACH_KP (0.0)
#define PDB_SW_APPROACH_KD (0.0)
#define PDB_SW_SURPLUS_STEP (0.01)
#define PDB_SW_SURPLUS_MIN (-0.05)
#define PDB_SW_SURPLUS_MAX (0.15)
#define PDB_SW_SURPLUS_GAIN (0.0)
#define PDB_SW_SURPLUS_WINDOW (1.5707963267948966)
#define PDB_CATCH_COST (0.0)
#define PDB_CATCH_TORQUE (1.0)
#define PDB_CATCH_BOX (1.0)
#define PDB_ENTER_Q1 (0.6)
#define PDB_ENTER_PEND (0.25)
#define PDB_ENTER_DPEND (6.0)
#define PDB_ENTER_COST (400.0)
#define PDB_EXIT_Q1 (1.2)
#define PDB_EXIT_PEND (0.6)
#define PDB_EXIT_DPEND (12.0)
#define PDB_PLAN_START_ANGLE (0.3)
#define PDB_PLAN_START_RATE (2.0)
#define PDB_PLAN_ABORT (1.3)
#define PDB_COMP_GAIN (0.09516258196404037)
#define PDB_COMP_LIMIT (0.2)
#define PDB_COMP_COULOMB1 (0.0)
#define PDB_COMP_COULOMB_GAIN (0.03)
#define PDB_COMP_COULOMB_MAX (0.1)
#define PDB_COMP_COULOMB_WIDTH (0.1)
#define PDB_COMP_COULOMB_INTENT (0.002)
#define PDB_COMP_INTENT_GAIN (0.3934693402873666)
#define PDB_EST_GATE_MARGIN (0.1)
#define PDB_EST_ANGLE_RANGE (1000000.0)
#define PDB_FEAS_TOL (1e-06)
#define PDB_PLAN_CLIMB_MARGIN (0.05)
#define PDB_REC_BRAKE_ENERGY (0.3)
#define PDB_REC_BRAKE_KP (0.2)
#define PDB_REC_BRAKE_KD (0.05)
#define PDB_REC_REST_ANGLE (0.3)
#define PDB_REC_REST_RATE (2.0)
#define PDB_X0_Q1 (-1.5707963267948966)
#define PDB_X0_DQ1 (0.0)
#define PDB_X0_Q2 (0.0)
#define PDB_X0_DQ2 (0.5)
#define PDB_DAQP_PRIMAL_TOL (1e-10)
#define PDB_PEND_UP 1
#define PDB_SW_ENERGY_PAPER 0
#define PDB_SW_GEOMETRY_RELATIVE 1
#define PDB_SW_LAW_REGULATED 1
#define PDB_SW_CENTRING_YIELD 0
#define PDB_CATCH_STEPS 30
#define PDB_CATCH_SUBSTEPS 1
#define PDB_QP_BACKEND_DAQP 1
#define PDB_QP_BACKEND_OSQP 0
#define PDB_QP_WARM_SHIFT 0
#define PDB_QP_MAX_ITER 400
#define PDB_EST_KIND 2
#define PDB_EST_DELAY 1
#define PDB_EST_N 5
#define PDB_EST_GATE 1
#define PDB_EST_GATE_MAX_MISSING 10
#define PDB_PLAN_LEN 150
#define PDB_RECOVERY 1
#define PDB_REC_ENERGY_STEPS 150
#define PDB_COMP_OBSERVER 1
#define PDB_COMP_FEEDFORWARD 1
#define PDB_COMP_ESTIMATE 1
#define PDB_COMP_INTENT_FILTER 1
#define PDB_EST_COULOMB 1
#define PDB_EST_STICK 1
#define PDB_PLAN_RUNGS 3
#define PDB_PLAN_MAIN_RUNG 0
#define PDB_LADDER_LEN_SUM 350

/* Work-array sizes of the generated model functions (pdb_model.c) */
#define PDB_F_SZ_ARG 2
#define PDB_F_SZ_RES 1
#define PDB_F_SZ_IW 0
#define PDB_F_SZ_W 14
#define PDB_JAC_SZ_ARG 2
#define PDB_JAC_SZ_RES 2
#define PDB_JAC_SZ_IW 0
#define PDB_JAC_SZ_W 30
#define PDB_RK4_SZ_ARG 5
#define PDB_RK4_SZ_RES 2
#define PDB_RK4_SZ_IW 0
#define PDB_RK4_SZ_W 34
#define PDB_ENERGY_TOTAL_SZ_ARG 1
#define PDB_ENERGY_TOTAL_SZ_RES 1
#define PDB_ENERGY_TOTAL_SZ_IW 0
#define PDB_ENERGY_TOTAL_SZ_W 7
#define PDB_ENERGY_PENDULUM_SZ_ARG 1
#define PDB_ENERGY_PENDULUM_SZ_RES 1
#define PDB_ENERGY_PENDULUM_SZ_IW 0
#define PDB_ENERGY_PENDULUM_SZ_W 4
#define PDB_EST_PREDICT_SZ_ARG 2
#define PDB_EST_PREDICT_SZ_RES 3
#define PDB_EST_PREDICT_SZ_IW 0
#define PDB_EST_PREDICT_SZ_W 360

extern const double PDB_K[PDB_N_STATE];
extern const double PDB_P4[16];
extern const double PDB_LX[PDB_N_ROWS * PDB_N_STATE];
extern const double PDB_LU[PDB_N_ROWS];
extern const double PDB_LO[PDB_N_ROWS];
extern const double PDB_HI[PDB_N_ROWS];
extern const double PDB_AQP[PDB_N_ROWS * PDB_N];
extern const double PDB_COMP_BD[4];
extern const double PDB_EST_Q[PDB_EST_N * PDB_EST_N];
extern const double PDB_EST_R[2];
extern const double PDB_EST_P0[PDB_EST_N];
extern const double PDB_KF_L[8];
extern const double PDB_KF_AD[16];
extern const double PDB_KF_BD[4];
extern const double PDB_EST_GATE_RATE[2];
extern const double PDB_PLAN_X[( PDB_PLAN_LEN + 1 ) * 4];
extern const double PDB_PLAN_U[PDB_PLAN_LEN];
extern const double PDB_PLAN_K[PDB_PLAN_LEN * 4];
extern const double PDB_LADDER_X[( PDB_LADDER_LEN_SUM + PDB_PLAN_RUNGS - 1 ) * 4];
extern const double PDB_LADDER_U[PDB_LADDER_LEN_SUM];
extern const double PDB_LADDER_K[PDB_LADDER_LEN_SUM * 4];
extern const double PDB_DAQP_M[PDB_N_ROWS * PDB_N];
extern const double PDB_DAQP_SCALING[PDB_N_ROWS];
extern const double PDB_DAQP_RINVD[PDB_N];
extern const int PDB_LADDER_LEN[PDB_PLAN_RUNGS - 1];
extern const int PDB_LADDER_START[PDB_PLAN_RUNGS - 1];

#endif /* PDB_DATA_H */
