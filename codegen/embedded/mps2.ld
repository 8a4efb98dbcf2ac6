/* Memory of QEMU's MPS2 boards mps2-an386 (Cortex-M4F) and mps2-an500 (Cortex-M7), which share
 * their ZBT SSRAM map: code at 0x0, RAM at 0x20000000. The stack takes
 * the top STACK_SIZE bytes of RAM; newlib's heap (used by stdio of the test program only,
 * never by the controller) grows from `end` up to it. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
STACK_SIZE = 16K;
ENTRY(Reset_Handler)

SECTIONS
{
    .text : {
        KEEP(*(.vectors))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH
    .data : {
        __data_start = .;
        *(.data*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);
    .bss (NOLOAD) : {
        __bss_start = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM
    end = .;
    __stack_top = ORIGIN(RAM) + LENGTH(RAM);
    __stack_limit = __stack_top - STACK_SIZE;
    ASSERT(end <= __stack_limit, "RAM overflow: .data + .bss reach the stack")
}
