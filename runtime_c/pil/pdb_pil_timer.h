/*
 * pdb_pil_timer.h: what the PIL firmwares (pdb_pil.c, pdb_pil_nmpc.c) share: the MPS2
 * board's CMSDK APB timer 0 as a tick counter, its calibration against a loop of a known
 * instruction count, and the stack's paint and high-water mark. Under QEMU's -icount shift=0 one tick of the
 * 25 MHz timer is 40 instructions (target/pil.py checks the calibration).
 */
#ifndef PDB_PIL_TIMER_H
#define PDB_PIL_TIMER_H

#include <stdint.h>

#define PAINT 0xC5C5C5C5u
#define PAINT_WORDS 8192u   /* 32 KB below main's frame (newlib's start-up puts the stack
                             * where semihosting's HEAPINFO says: paint relative to it) */

/* a 32-bit down counter on the 25 MHz peripheral clock (SysTick's 24 bits wrap within one
 * OSQP step) */
#define TIMER0_CTRL (*(volatile uint32_t *)0x40000000u)
#define TIMER0_VALUE (*(volatile uint32_t *)0x40000004u)
#define TIMER0_RELOAD (*(volatile uint32_t *)0x40000008u)

#define CALIB_LOOPS 1000000u   /* two instructions each: subs, bne */

static uint32_t ticks_at_start;

static inline void timer_enable(void)
{
    TIMER0_RELOAD = 0xFFFFFFFFu;
    TIMER0_VALUE = 0xFFFFFFFFu;
    TIMER0_CTRL = 1u;         /* enable, no interrupt */
}

static inline void ticks_start(void)
{
    ticks_at_start = TIMER0_VALUE;
}

/* ticks since ticks_start (modulo 2^32: 171 s of virtual time under -icount) */
static inline uint32_t ticks_stop(void)
{
    return ticks_at_start - TIMER0_VALUE;
}

static inline uint32_t calibrate(void)
{
    uint32_t n = CALIB_LOOPS;
    ticks_start();
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return ticks_stop();
}

/* the PAINT_WORDS words just below sp (main's own frame, read by "mov %0, sp" there);
 * always inlined: a call's own frame would lie in the words being painted */
#define PDB_PIL_INLINE static inline __attribute__((always_inline))

PDB_PIL_INLINE volatile uint32_t *stack_top(uintptr_t sp)
{
    return (volatile uint32_t *)(sp & ~(uintptr_t)7u) - 4;
}

PDB_PIL_INLINE void stack_paint(uintptr_t sp)
{
    volatile uint32_t *here = stack_top(sp), *p;
    for (p = here - PAINT_WORDS; p < here; ++p) {
        *p = PAINT;
    }
}

/* bytes below sp written since stack_paint (PAINT_WORDS * 4 or more means: at least that) */
PDB_PIL_INLINE uintptr_t stack_used(uintptr_t sp)
{
    volatile uint32_t *here = stack_top(sp), *p;
    for (p = here - PAINT_WORDS; p < here && *p == PAINT; ++p) {
    }
    return sp - (uintptr_t)p;
}

#endif /* PDB_PIL_TIMER_H */
