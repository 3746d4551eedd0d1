/*
 * Cortex-M HAL (ARMv7-M: M4F and M7): SysTick on the processor clock with a wrap counter,
 * ARM semihosting (BKPT 0xAB) for files and exit, stack high-water mark from the pattern the
 * reset handler paints over the stack region.
 */
#include <stdint.h>

#include "fw_hal.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_RELOAD 0x00FFFFFFu

#define SYS_OPEN 0x01
#define SYS_CLOSE 0x02
#define SYS_WRITE 0x05
#define SYS_READ 0x06
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define SEMI_MODE_RB 1
#define SEMI_MODE_WB 5

#define STACK_PAINT 0xA5A5A5A5u

extern uint32_t _stack_bottom;
extern uint32_t _stack_top;

static volatile uint32_t systick_wraps;

void SysTick_Handler(void) { systick_wraps++; }

static int semihost(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void hal_init(void)
{
    SYST_CSR = 0;
    SYST_RVR = SYST_RELOAD;
    SYST_CVR = 0;
    systick_wraps = 0;
    SYST_CSR = 7u; /* processor clock, interrupt on wrap, enable */
}

uint64_t hal_ticks(void)
{
    uint32_t wraps, val;
    do {
        wraps = systick_wraps;
        val = SYST_CVR;
    } while (wraps != systick_wraps);
    return (uint64_t)wraps * (SYST_RELOAD + 1u) + (SYST_RELOAD - val);
}

void hal_spin(uint32_t n)
{
    if (n == 0) {
        return;
    }
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

static uint32_t str_len(const char *s)
{
    uint32_t n = 0;
    while (s[n]) {
        ++n;
    }
    return n;
}

int hal_open(const char *name, int mode)
{
    uint32_t args[3];
    args[0] = (uint32_t)(uintptr_t)name;
    args[1] = mode ? SEMI_MODE_WB : SEMI_MODE_RB;
    args[2] = str_len(name);
    return semihost(SYS_OPEN, args);
}

uint32_t hal_read(int fd, void *buf, uint32_t len)
{
    uint32_t args[3];
    args[0] = (uint32_t)fd;
    args[1] = (uint32_t)(uintptr_t)buf;
    args[2] = len;
    return len - (uint32_t)semihost(SYS_READ, args);
}

int hal_write(int fd, const void *buf, uint32_t len)
{
    uint32_t args[3];
    args[0] = (uint32_t)fd;
    args[1] = (uint32_t)(uintptr_t)buf;
    args[2] = len;
    return semihost(SYS_WRITE, args) == 0 ? 0 : -1;
}

void hal_close(int fd)
{
    uint32_t args[1];
    args[0] = (uint32_t)fd;
    semihost(SYS_CLOSE, args);
}

void hal_exit(int status)
{
    uint32_t args[2];
    args[0] = ADP_STOPPED_APPLICATION_EXIT;
    args[1] = (uint32_t)status;
    for (;;) {
        semihost(SYS_EXIT_EXTENDED, args);
    }
}

uint32_t hal_stack_high_water(void)
{
    const uint32_t *p = &_stack_bottom;
    while (p < &_stack_top && *p == STACK_PAINT) {
        ++p;
    }
    return (uint32_t)((uintptr_t)&_stack_top - (uintptr_t)p);
}
