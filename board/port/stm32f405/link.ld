/*
 * rotorlink-f405 memory layout (RM0090 2.3.1 Figure 2 / 3.3 Table 5): 1 MiB
 * flash at 0x08000000, 112 + 16 KiB contiguous SRAM1/SRAM2 at 0x20000000,
 * 64 KiB CCM at 0x10000000 (data only, no DMA; unused for now).
 * The vector table (0x188 bytes) opens the image; the image header of
 * protocol/IMAGE.md sits at offset 0x200.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM   (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

ENTRY(Reset_Handler)

_stack_size = 4K;

SECTIONS
{
    /* One output section from the image start, so every padding byte in it
     * is 0xFF like erased flash (FILL): the ELF, the .bin and the flash then
     * hold the same bytes, and the header CRC covers exactly those. */
    .text ORIGIN(FLASH) :
    {
        KEEP(*(.isr_vector))
        ASSERT(. == 0x188, "vector table must be 0x188 bytes (RM0090 Table 61)");
        FILL(0xFF);
        . = 0x200;
        KEEP(*(.image_header))
        ASSERT(. == 0x220, "image header must be 32 bytes at 0x200 (protocol/IMAGE.md)");
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(8);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    _sidata = LOADADDR(.data);
    .data :
    {
        . = ALIGN(4);
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    /* Survives a reset: never copied nor zeroed (Reset_Handler). */
    .noinit (NOLOAD) :
    {
        . = ALIGN(4);
        *(.noinit .noinit.*)
        . = ALIGN(4);
    } > RAM

    .stack (NOLOAD) :
    {
        . = ALIGN(8);
        . = . + _stack_size;
        . = ALIGN(8);
    } > RAM
    _estack = ORIGIN(RAM) + LENGTH(RAM);
    _image_end = LOADADDR(.data) + SIZEOF(.data);

    /DISCARD/ : { *(.ARM.attributes.*) }
}

/* No heap: malloc must never be linked in. */
ASSERT(!DEFINED(malloc) && !DEFINED(_malloc_r) && !DEFINED(_sbrk), "rotorlink firmware uses no heap, but malloc got linked in")
