/* Memory map of qemu's mps2-an385 (Cortex-M3), restricted to the DUE's sizes so that an image
   that links here fits the SAM3X8E: code in SSRAM1 at 0x0 (qemu: 4 MB; the DUE: 512 KB flash),
   data in SSRAM2/3 at 0x20000000 (qemu: 4 MB; the DUE: 96 KB SRAM). */
ENTRY(reset_handler)

MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 512K
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 96K
}

__stack_top = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
        __init_array_start = .;
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array))
        __init_array_end = .;
        . = ALIGN(4);
    } > CODE

    .ARM.exidx : { *(.ARM.exidx*) } > CODE

    __data_load = LOADADDR(.data);
    .data : ALIGN(4)
    {
        __data_start = .;
        *(.data*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > CODE

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
        end = .;
        _end = .;
    } > RAM

    /* newlib's _sbrk (nosys) needs `end`; nothing here allocates, the linker checks the rest. */
    ASSERT(__bss_end + 4K <= __stack_top, "no room left for a 4 KB stack")
}
