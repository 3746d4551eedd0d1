/* Oversized regions at the same addresses, only to measure an image that overflows its board. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 256M
}
INCLUDE sections.ld
