/* Cortex-M7 on QEMU mps2-an500: 4 MB code SSRAM at 0x0, 4 MB data SSRAM at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4096K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4096K
}
INCLUDE sections.ld
