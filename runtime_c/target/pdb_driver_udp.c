/*
 * pdb_driver_udp.c: the target's side of the UDP link.
 *
 * Start-up: open() sends "hello" actuator packets (seq 0xFFFFFFFF, u = 0) until
 * the plant answers with the measurement of sample 0. Then, at sample k, read()
 * drains the socket without blocking and keeps the newest valid measurement with
 * seq <= k and newer than the last one; malformed packets (length, magic, version,
 * checksum, non-finite values), duplicates and late or reordered ones are dropped
 * and counted, and so are measurements beyond the plausibility limits (max_angle,
 * max_rate: PDB_IO_IMPLAUSIBLE; a CRC-valid 1.7e308 is not a measurement). The
 * socket is connected to the plant, so other senders are not heard.
 * Freshness: each step takes every pending datagram, up to MAX_PACKETS_PER_STEP,
 * which is more than the socket's default queue holds (about 200 of these small
 * datagrams with Linux's 208 KiB rmem_default): a burst of junk from the plant's
 * address is drained in the step it arrives, so the real measurement behind it is
 * still fresh. A sustained flood beyond that bound leaves the rest for the next
 * step (the bound keeps the step's time: about 1 us per datagram), the
 * measurement goes stale, and the timeout below brings the torque to zero.
 * With no fresh measurement the last one is held (PDB_IO_STALE); after
 * more than timeout_steps samples without one, PDB_IO_TIMEOUT tells the target to
 * bring the torque to zero. write() sends the torque for sample k.
 */
#define _POSIX_C_SOURCE 200112L

#include "pdb_driver_udp.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "pdb_packet.h"

#define HELLO_SEQ 0xFFFFFFFFu
/* at most this many datagrams are taken per step: a flood cannot hold the step, and a
 * burst as large as the socket's default queue is drained within one step */
#define MAX_PACKETS_PER_STEP 1024

static struct sockaddr_in plant_addr(const pdb_udp_t *s)
{
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)s->plant_port);
    (void)inet_pton(AF_INET, s->plant_host, &a.sin_addr);
    return a;
}

static void send_actuator(pdb_udp_t *s, uint32_t seq, double u, uint32_t flags)
{
    unsigned char buf[PDB_PKT_ACTUATOR_LEN];
    pdb_actuator_pkt_t a;
    struct sockaddr_in to = plant_addr(s);
    a.seq = seq;
    a.flags = flags;
    a.u = u;
    pdb_pkt_encode_actuator(&a, buf);
    (void)sendto(s->fd, buf, sizeof buf, 0, (const struct sockaddr *)&to, sizeof to);   /* connected: same peer */
}

/* within the configured limits (a limit of 0 is off) */
static int plausible(const pdb_udp_t *s, const double y[4], int angles_only)
{
    int i;
    for (i = 0; i < 4; i += angles_only ? 2 : 1) {
        double lim = (i % 2 == 0) ? s->max_angle : s->max_rate;
        if (lim > 0.0 && !(fabs(y[i]) <= lim)) {
            return 0;
        }
    }
    return 1;
}

/* take every pending datagram; keep the newest valid measurement with seq <= k_max */
static uint32_t drain(pdb_udp_t *s, uint32_t k_max, int *fresh)
{
    unsigned char buf[256];
    uint32_t flags = 0u;
    int taken;
    for (taken = 0; taken < MAX_PACKETS_PER_STEP; ++taken) {
        pdb_sensor_pkt_t p;
        ssize_t n = recv(s->fd, buf, sizeof buf, MSG_DONTWAIT);
        if (n < 0) {
            break;   /* EAGAIN: nothing more (other errors: treated the same, counted as no data) */
        }
        if (pdb_pkt_decode_sensor(buf, (size_t)n, &p) != PDB_PKT_OK) {
            ++s->stats.rejected_bad;
            flags |= PDB_IO_REJECTED;
            continue;
        }
        if (!plausible(s, p.y, p.angles_only)) {
            ++s->stats.rejected_implausible;
            flags |= PDB_IO_REJECTED | PDB_IO_IMPLAUSIBLE;
            continue;
        }
        if (p.seq > k_max || (s->have && p.seq <= s->last_seq)) {
            ++s->stats.rejected_old;   /* duplicate, late, reordered (or from the future) */
            flags |= PDB_IO_REJECTED;
            continue;
        }
        ++s->stats.received;
        s->have = 1;
        s->last_seq = p.seq;
        s->plant_flags = p.flags;
        memcpy(s->y, p.y, sizeof s->y);
        s->angles_only = p.angles_only;
        *fresh = (p.seq == k_max);
    }
    return flags;
}

static int udp_open(void *state)
{
    pdb_udp_t *s = state;
    struct sockaddr_in local, probe;
    struct timespec pause = {0, 20000000L};
    int waited = 0, fresh = 0;
    s->fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (s->fd < 0) {
        perror("pendubot_target: udp socket");
        return -1;
    }
    if (inet_pton(AF_INET, s->plant_host, &probe.sin_addr) != 1) {
        fprintf(stderr, "pendubot_target: --plant-host %s: not a numeric IPv4 address\n", s->plant_host);
        return -1;
    }
    memset(&local, 0, sizeof local);
    local.sin_family = AF_INET;
    local.sin_port = htons((uint16_t)s->local_port);
    local.sin_addr.s_addr = htonl(INADDR_ANY);
    if (bind(s->fd, (const struct sockaddr *)&local, sizeof local) != 0) {
        perror("pendubot_target: udp bind");
        return -1;
    }
    {   /* connected: only the plant's datagrams are received */
        struct sockaddr_in to = plant_addr(s);
        if (connect(s->fd, (const struct sockaddr *)&to, sizeof to) != 0) {
            perror("pendubot_target: udp connect");
            return -1;
        }
    }
    s->have = 0;
    s->age = 0;
    memset(&s->stats, 0, sizeof s->stats);
    while (waited < s->connect_ms) {
        send_actuator(s, HELLO_SEQ, 0.0, 0u);
        (void)nanosleep(&pause, NULL);
        waited += 20;
        (void)drain(s, 0u, &fresh);
        if (s->have && s->last_seq == 0u) {
            return 0;
        }
    }
    fprintf(stderr, "pendubot_target: no measurement from the plant at %s:%d within %d ms\n",
            s->plant_host, s->plant_port, s->connect_ms);
    return -1;
}

static uint32_t udp_read(void *state, uint32_t k, double y[4])
{
    pdb_udp_t *s = state;
    int fresh = (k == 0u && s->have && s->last_seq == 0u);
    uint32_t flags = drain(s, k, &fresh);
    if (fresh) {
        s->age = 0;
    } else {
        ++s->age;
        ++s->stats.stale_steps;
        flags |= PDB_IO_STALE;
        if (s->age > s->timeout_steps) {
            ++s->stats.timeout_steps;
            flags |= PDB_IO_TIMEOUT;
        }
    }
    if (s->plant_flags != 0u) {
        flags |= PDB_IO_PLANT_FLAG;
    }
    memcpy(y, s->y, sizeof s->y);
    return flags | (s->angles_only ? PDB_IO_ANGLES : 0u);
}

static void udp_write(void *state, uint32_t k, double u, int status)
{
    send_actuator((pdb_udp_t *)state, k, u, (uint32_t)status);
}

static void udp_close(void *state)
{
    pdb_udp_t *s = state;
    if (s->fd >= 0) {
        (void)close(s->fd);
        s->fd = -1;
    }
}

pdb_driver_t pdb_driver_udp(pdb_udp_t *udp)
{
    pdb_driver_t d = {"udp", NULL, udp_open, udp_read, udp_write, udp_close};
    d.state = udp;
    return d;
}
