/*
 * pdb_packet.h: the UDP packets between the target and the plant (or a rig's I/O
 * box): version 1, and a version 2 sensor packet with angles only. Little-endian, fixed size, CRC-32 (IEEE 802.3, as zlib.crc32)
 * over every byte before the checksum.
 *
 * sensor   (plant -> target), 52 bytes:
 *   0 u32 magic 0x53424450 ("PDBS")   4 u16 version = 1   6 u16 length = 52
 *   8 u32 seq (the sample k it measures)  12 u32 flags (plant side, e.g. PDB_PKT_CMD_TIMEOUT)
 *  16 f64 q1, dq1, q2, dq2              48 u32 crc32 of bytes [0, 48)
 * sensor, version 2 (angles only, as the paper's rig measures), 36 bytes:
 *   0 u32 magic "PDBS"   4 u16 version = 2   6 u16 length = 36   8 u32 seq   12 u32 flags
 *  16 f64 q1, q2 (rad; multi-turn or wrapped)  32 u32 crc32 of bytes [0, 32)
 *   The target runs the angle step (pdb_step_angles: its estimator) on these.
 * actuator (target -> plant), 28 bytes:
 *   0 u32 magic 0x41424450 ("PDBA")   4 u16 version = 1   6 u16 length = 28
 *   8 u32 seq (the sample k it is for) 12 u32 flags (the controller's status, pdb_status_t)
 *  16 f64 u (N m, to hold from sample k on)  24 u32 crc32 of bytes [0, 24)
 */
#ifndef PDB_PACKET_H
#define PDB_PACKET_H

#include <stddef.h>
#include <stdint.h>

#define PDB_PKT_VERSION 1u
#define PDB_PKT_SENSOR_MAGIC 0x53424450u
#define PDB_PKT_ACTUATOR_MAGIC 0x41424450u
#define PDB_PKT_SENSOR_LEN 52u
#define PDB_PKT_SENSOR_V2 2u
#define PDB_PKT_SENSOR_V2_LEN 36u
#define PDB_PKT_ACTUATOR_LEN 28u
/* sensor flags: the plant applied zero torque because commands stopped coming */
#define PDB_PKT_CMD_TIMEOUT 1u

typedef enum {
    PDB_PKT_OK = 0,
    PDB_PKT_BAD_LENGTH = 1,
    PDB_PKT_BAD_MAGIC = 2,
    PDB_PKT_BAD_VERSION = 3,
    PDB_PKT_BAD_CRC = 4,
    PDB_PKT_NONFINITE = 5
} pdb_pkt_status_t;

typedef struct {
    uint32_t seq;
    uint32_t flags;
    double y[4];       /* version 2: y[0] = q1, y[2] = q2, the rates NaN */
    int angles_only;   /* 1 for a version 2 packet */
} pdb_sensor_pkt_t;

typedef struct {
    uint32_t seq;
    uint32_t flags;
    double u;
} pdb_actuator_pkt_t;

uint32_t pdb_crc32(const unsigned char *p, size_t n);
void pdb_pkt_encode_sensor(const pdb_sensor_pkt_t *s, unsigned char out[PDB_PKT_SENSOR_LEN]);
/* version 2: s->y[0] and s->y[2] only */
void pdb_pkt_encode_sensor_v2(const pdb_sensor_pkt_t *s, unsigned char out[PDB_PKT_SENSOR_V2_LEN]);
void pdb_pkt_encode_actuator(const pdb_actuator_pkt_t *a, unsigned char out[PDB_PKT_ACTUATOR_LEN]);
/* either version (told apart by its version field; the length must match it) */
pdb_pkt_status_t pdb_pkt_decode_sensor(const unsigned char *p, size_t n, pdb_sensor_pkt_t *s);
pdb_pkt_status_t pdb_pkt_decode_actuator(const unsigned char *p, size_t n, pdb_actuator_pkt_t *a);

#endif /* PDB_PACKET_H */
