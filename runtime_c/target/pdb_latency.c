/*
 * pdb_latency.c: how long this machine takes the CPU away from a running program.
 * Spins for S seconds (default 5) reading CLOCK_MONOTONIC and reports the largest
 * gap between two consecutive reads and how many exceed 1 ms and 10 ms. It runs
 * as an ordinary process (SCHED_FIFO would trigger the kernel's real-time
 * throttling of a spinning task); on an idle machine with a core to spare, gaps
 * of milliseconds are the hypervisor pausing the virtual CPU.
 *   pdb_latency [SECONDS]
 */
#define _POSIX_C_SOURCE 199309L

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 5.0;
    long long t0, prev, worst = 0, span;
    long over1 = 0, over10 = 0;
    if (!(seconds > 0.0 && seconds <= 3600.0)) {
        fprintf(stderr, "pdb_latency: SECONDS = %s: must be in (0, 3600]\n", argv[1]);
        return 2;
    }
    span = (long long)(seconds * 1e9);
    t0 = prev = now_ns();
    while (prev - t0 < span) {
        long long t = now_ns(), gap = t - prev;
        if (gap > worst) {
            worst = gap;
        }
        over1 += gap > 1000000LL;
        over10 += gap > 10000000LL;
        prev = t;
    }
    printf("spinning %.0f s: largest gap %.3f ms; gaps over 1 ms: %ld, over 10 ms: %ld\n", seconds,
           worst / 1e6, over1, over10);
    return 0;
}
