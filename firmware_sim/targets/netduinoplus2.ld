/* Cortex-M4F on QEMU netduinoplus2 (STM32F405): 1 MB flash at 0x08000000, 128 KB main SRAM. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1024K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 128K
}
INCLUDE sections.ld
