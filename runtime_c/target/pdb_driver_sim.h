/* pdb_driver_sim.h: the plant simulated in-process (software in the loop). */
#ifndef PDB_DRIVER_SIM_H
#define PDB_DRIVER_SIM_H

#include <stdint.h>

#include "pdb_driver.h"
#include "pdb_truth.h"

typedef struct {
    double x[4];            /* the true plant state */
    double disturbance;     /* constant torque added at the plant input, N m */
    double noise_angle;     /* standard deviation of the angle noise, rad */
    double noise_rate;      /* standard deviation of the rate noise, rad/s */
    long counts_per_rev;    /* encoder quantization of the angles (0: none) */
    int angles_only;          /* read() hands the angles only (PDB_IO_ANGLES), as a rig's encoders */
    uint64_t rng;           /* xorshift64* state (seed) */
    int truth;              /* 1: the plant is the campaign's truth plant pdb_truth_rk4 with p */
    double p[PDB_TRUTH_NP]; /* its parameters (pdb_truth.h order) */
} pdb_sim_t;

pdb_driver_t pdb_driver_sim(pdb_sim_t *sim);

#endif /* PDB_DRIVER_SIM_H */
