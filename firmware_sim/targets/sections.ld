/*
 * Section layout shared by the Cortex-M targets: code and constants (weights) in FLASH, .data
 * copied to RAM, .bss zeroed, then a reserved stack of FW_STACK_SIZE bytes at the end of the
 * static RAM (no heap: the firmware uses no dynamic memory).
 */
ENTRY(Reset_Handler)
FW_STACK_SIZE = DEFINED(FW_STACK_SIZE) ? FW_STACK_SIZE : 0x2000;

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : { *(.text*) *(.glue_7) *(.glue_7t) } > FLASH
    .rodata : { . = ALIGN(4); *(.rodata*) . = ALIGN(4); } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data : { . = ALIGN(4); _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH
    .bss (NOLOAD) : { . = ALIGN(4); _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
    .stack (NOLOAD) : { . = ALIGN(8); _stack_bottom = .; . += FW_STACK_SIZE; . = ALIGN(8); _stack_top = .; } > RAM
}
