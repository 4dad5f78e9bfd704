/* The MPS2 AN500 (Cortex-M7) as QEMU emulates it: everything in the 4 MB of
 * SSRAM at 0x0. QEMU's -kernel loads each section at its address and newlib's
 * rdimon start-up does not copy .data from flash, so .data and .bss live in RAM
 * at their load addresses (no separate flash image). */
ENTRY(pdb_reset_handler)

MEMORY
{
    RAM (rwx) : ORIGIN = 0x00000000, LENGTH = 4M
}

/* the initial stack (vector table); newlib's rdimon start-up then moves the stack
 * to where semihosting's HEAPINFO puts it */
__stack = ORIGIN(RAM) + LENGTH(RAM);
__stack_size = 64K;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > RAM
    .text :
    {
        *(.text*)
        KEEP(*(.init))
        KEEP(*(.fini))
        *(.rodata*)
        . = ALIGN(4);
    } > RAM
    .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > RAM
    .ARM.exidx : { __exidx_start = .; *(.ARM.exidx*) __exidx_end = .; } > RAM
    .preinit_array : { PROVIDE_HIDDEN(__preinit_array_start = .); KEEP(*(.preinit_array*)); PROVIDE_HIDDEN(__preinit_array_end = .); } > RAM
    .init_array : { PROVIDE_HIDDEN(__init_array_start = .); KEEP(*(SORT(.init_array.*))); KEEP(*(.init_array*)); PROVIDE_HIDDEN(__init_array_end = .); } > RAM
    .fini_array : { PROVIDE_HIDDEN(__fini_array_start = .); KEEP(*(SORT(.fini_array.*))); KEEP(*(.fini_array*)); PROVIDE_HIDDEN(__fini_array_end = .); } > RAM
    .data : { . = ALIGN(8); *(.data*) . = ALIGN(8); } > RAM
    .bss (NOLOAD) :
    {
        . = ALIGN(8);
        __bss_start__ = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        __bss_end__ = .;
    } > RAM
    end = .;
    _end = .;
    __end__ = .;
    ASSERT(end + __stack_size <= __stack, "image, heap and stack do not fit in the 4 MB of RAM")
}
