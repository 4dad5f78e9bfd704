/*
 * pdb_startup.c: the vector table and reset handler of the PIL firmware (Cortex-M7).
 * The reset handler grants the FPU (CP10/CP11 full access in CPACR) before any
 * floating-point instruction, then enters newlib's start-up (_start: .bss, stdio
 * by semihosting, main, exit with main's status).
 */
#include <stdint.h>

extern void _start(void);
extern uint32_t __stack;
void pdb_reset_handler(void);
void pdb_fault_handler(void);

#define CPACR (*(volatile uint32_t *)0xE000ED88u)

void pdb_reset_handler(void)
{
    CPACR |= (0xFu << 20);
    __asm volatile("dsb\n\tisb" ::: "memory");
    _start();
    for (;;) {
    }
}

/* a fault: stop here (QEMU's timeout reports it; there is nothing to recover) */
void pdb_fault_handler(void)
{
    for (;;) {
    }
}

typedef void (*pdb_vector_t)(void);

/* initial stack pointer, reset, NMI, hard fault, memory management, bus, usage */
__attribute__((section(".isr_vector"), used)) const pdb_vector_t pdb_vectors[7] = {
    (pdb_vector_t)(uintptr_t)&__stack, pdb_reset_handler, pdb_fault_handler, pdb_fault_handler,
    pdb_fault_handler, pdb_fault_handler, pdb_fault_handler};
