/* pdb_packet.c: encoding, decoding and checking the UDP packets (pdb_packet.h). */
#include "pdb_packet.h"

#include <math.h>
#include <string.h>

uint32_t pdb_crc32(const unsigned char *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    int k;
    for (i = 0; i < n; ++i) {
        c ^= p[i];
        for (k = 0; k < 8; ++k) {
            c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
        }
    }
    return c ^ 0xFFFFFFFFu;
}

static void put_u16(unsigned char *p, uint32_t v)
{
    p[0] = (unsigned char)(v & 0xFFu);
    p[1] = (unsigned char)((v >> 8) & 0xFFu);
}

static void put_u32(unsigned char *p, uint32_t v)
{
    put_u16(p, v & 0xFFFFu);
    put_u16(p + 2, v >> 16);
}

static uint32_t get_u16(const unsigned char *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8);
}

static uint32_t get_u32(const unsigned char *p)
{
    return get_u16(p) | (get_u16(p + 2) << 16);
}

/* doubles travel as their IEEE 754 bit pattern, little-endian */
static void put_f64(unsigned char *p, double v)
{
    uint64_t b;
    memcpy(&b, &v, sizeof b);
    put_u32(p, (uint32_t)(b & 0xFFFFFFFFu));
    put_u32(p + 4, (uint32_t)(b >> 32));
}

static double get_f64(const unsigned char *p)
{
    uint64_t b = (uint64_t)get_u32(p) | ((uint64_t)get_u32(p + 4) << 32);
    double v;
    memcpy(&v, &b, sizeof v);
    return v;
}

static void header(unsigned char *p, uint32_t magic, uint32_t version, uint32_t len, uint32_t seq,
                   uint32_t flags)
{
    put_u32(p, magic);
    put_u16(p + 4, version);
    put_u16(p + 6, len);
    put_u32(p + 8, seq);
    put_u32(p + 12, flags);
}

void pdb_pkt_encode_sensor(const pdb_sensor_pkt_t *s, unsigned char out[PDB_PKT_SENSOR_LEN])
{
    int i;
    header(out, PDB_PKT_SENSOR_MAGIC, PDB_PKT_VERSION, PDB_PKT_SENSOR_LEN, s->seq, s->flags);
    for (i = 0; i < 4; ++i) {
        put_f64(out + 16 + 8 * i, s->y[i]);
    }
    put_u32(out + 48, pdb_crc32(out, 48));
}

void pdb_pkt_encode_sensor_v2(const pdb_sensor_pkt_t *s, unsigned char out[PDB_PKT_SENSOR_V2_LEN])
{
    header(out, PDB_PKT_SENSOR_MAGIC, PDB_PKT_SENSOR_V2, PDB_PKT_SENSOR_V2_LEN, s->seq, s->flags);
    put_f64(out + 16, s->y[0]);
    put_f64(out + 24, s->y[2]);
    put_u32(out + 32, pdb_crc32(out, 32));
}

void pdb_pkt_encode_actuator(const pdb_actuator_pkt_t *a, unsigned char out[PDB_PKT_ACTUATOR_LEN])
{
    header(out, PDB_PKT_ACTUATOR_MAGIC, PDB_PKT_VERSION, PDB_PKT_ACTUATOR_LEN, a->seq, a->flags);
    put_f64(out + 16, a->u);
    put_u32(out + 24, pdb_crc32(out, 24));
}

static pdb_pkt_status_t check(const unsigned char *p, size_t n, uint32_t magic, uint32_t version,
                              uint32_t len)
{
    if (n != len) {
        return PDB_PKT_BAD_LENGTH;
    }
    if (get_u32(p) != magic) {
        return PDB_PKT_BAD_MAGIC;
    }
    if (get_u16(p + 4) != version) {
        return PDB_PKT_BAD_VERSION;
    }
    if (get_u16(p + 6) != len) {
        return PDB_PKT_BAD_LENGTH;
    }
    if (get_u32(p + len - 4) != pdb_crc32(p, len - 4)) {
        return PDB_PKT_BAD_CRC;
    }
    return PDB_PKT_OK;
}

pdb_pkt_status_t pdb_pkt_decode_sensor(const unsigned char *p, size_t n, pdb_sensor_pkt_t *s)
{
    int i;
    pdb_pkt_status_t st;
    if (n >= 8 && get_u16(p + 4) == PDB_PKT_SENSOR_V2) {
        st = check(p, n, PDB_PKT_SENSOR_MAGIC, PDB_PKT_SENSOR_V2, PDB_PKT_SENSOR_V2_LEN);
        if (st != PDB_PKT_OK) {
            return st;
        }
        s->seq = get_u32(p + 8);
        s->flags = get_u32(p + 12);
        s->angles_only = 1;
        s->y[0] = get_f64(p + 16);
        s->y[2] = get_f64(p + 24);
        s->y[1] = s->y[3] = NAN;
        return (isfinite(s->y[0]) && isfinite(s->y[2])) ? PDB_PKT_OK : PDB_PKT_NONFINITE;
    }
    st = check(p, n, PDB_PKT_SENSOR_MAGIC, PDB_PKT_VERSION, PDB_PKT_SENSOR_LEN);
    if (st != PDB_PKT_OK) {
        return st;
    }
    s->seq = get_u32(p + 8);
    s->flags = get_u32(p + 12);
    s->angles_only = 0;
    for (i = 0; i < 4; ++i) {
        s->y[i] = get_f64(p + 16 + 8 * i);
        if (!isfinite(s->y[i])) {
            return PDB_PKT_NONFINITE;
        }
    }
    return PDB_PKT_OK;
}

pdb_pkt_status_t pdb_pkt_decode_actuator(const unsigned char *p, size_t n, pdb_actuator_pkt_t *a)
{
    pdb_pkt_status_t st = check(p, n, PDB_PKT_ACTUATOR_MAGIC, PDB_PKT_VERSION, PDB_PKT_ACTUATOR_LEN);
    if (st != PDB_PKT_OK) {
        return st;
    }
    a->seq = get_u32(p + 8);
    a->flags = get_u32(p + 12);
    a->u = get_f64(p + 16);
    return isfinite(a->u) ? PDB_PKT_OK : PDB_PKT_NONFINITE;
}
