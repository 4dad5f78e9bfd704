/* pdb_driver_udp.h: sensor and actuator packets over UDP (pdb_packet.h), so the
 * plant, or a rig's I/O box, runs in another process or on another machine. */
#ifndef PDB_DRIVER_UDP_H
#define PDB_DRIVER_UDP_H

#include <stdint.h>

#include "pdb_driver.h"

typedef struct {
    const char *plant_host;   /* where the plant listens (numeric IPv4) */
    int plant_port;
    int local_port;           /* 0: any */
    int timeout_steps;        /* no fresh measurement for more than this: zero torque */
    int connect_ms;           /* how long open() waits for the plant's first measurement */
    double max_angle;         /* plausibility: |q1|, |q2| above this (rad) is dropped; 0: off */
    double max_rate;          /* plausibility: |dq1|, |dq2| above this (rad/s) is dropped; 0: off */
    /* internal */
    int fd;
    int have;                 /* a measurement has been received */
    uint32_t last_seq;
    uint32_t plant_flags;
    double y[4];
    int angles_only;          /* the last measurement was a version 2 packet (angles) */
    int age;                  /* steps since the last fresh measurement */
    pdb_io_stats_t stats;
} pdb_udp_t;

pdb_driver_t pdb_driver_udp(pdb_udp_t *udp);

#endif /* PDB_DRIVER_UDP_H */
