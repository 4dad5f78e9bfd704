/*
 * pdb_driver.h: the I/O the real-time target needs, behind one small interface.
 * A driver for a real rig implements these four calls for its I/O board (see the
 * README, "Putting the target on a rig"): encoders in, torque command out.
 */
#ifndef PDB_DRIVER_H
#define PDB_DRIVER_H

#include <stdint.h>

/* bits of the io flags a read returns (logged per step) */
#define PDB_IO_STALE 1u      /* no fresh measurement this step: the last one is held */
#define PDB_IO_TIMEOUT 2u    /* none for longer than the timeout: torque goes to zero */
#define PDB_IO_REJECTED 4u   /* packets were dropped this step (bad, duplicate, late) */
#define PDB_IO_PLANT_FLAG 8u /* the plant reported a flag (e.g. it zeroed a stale command) */
#define PDB_IO_IMPLAUSIBLE 16u /* a measurement beyond the plausibility limits was dropped */
#define PDB_IO_ANGLES 32u    /* y holds angles only (y[0] = q1, y[2] = q2): the target runs the
                                angle step (pdb_step_angles, the configured estimator) */

typedef struct {
    const char *name;
    void *state;
    /* 0 on success; otherwise the driver could not start (message on stderr) */
    int (*open)(void *state);
    /* y: the measurement of sample k (the full state, or the angles with PDB_IO_ANGLES);
     * returns the PDB_IO_* flags of this step */
    uint32_t (*read)(void *state, uint32_t k, double y[4]);
    /* the torque to hold from sample k on, and the controller's status */
    void (*write)(void *state, uint32_t k, double u, int status);
    void (*close)(void *state);
} pdb_driver_t;

/* counters a driver keeps for the summary */
typedef struct {
    uint32_t received, rejected_bad, rejected_old, stale_steps, timeout_steps, rejected_implausible;
} pdb_io_stats_t;

#endif /* PDB_DRIVER_H */
