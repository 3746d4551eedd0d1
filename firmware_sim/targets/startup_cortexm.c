/*
 * Startup for the ARMv7-M targets (Cortex-M4F netduinoplus2, Cortex-M7 mps2-an500): vector
 * table, reset handler that enables the FPU first (hard-float code faults otherwise), paints
 * the stack for the high-water mark, copies .data, zeroes .bss and calls main.
 */
#include <stdint.h>

#include "fw_hal.h"

#define STACK_PAINT 0xA5A5A5A5u
#define STACK_PAINT_MARGIN_WORDS 16u

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _stack_bottom, _stack_top;
extern int main(void);

void Reset_Handler(void);
void SysTick_Handler(void);
void Fault_Handler(void);

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&_stack_top,
    Reset_Handler,
    Fault_Handler, /* NMI */
    Fault_Handler, /* HardFault */
    Fault_Handler, /* MemManage */
    Fault_Handler, /* BusFault */
    Fault_Handler, /* UsageFault */
    0, 0, 0, 0,
    Fault_Handler, /* SVCall */
    Fault_Handler, /* DebugMonitor */
    0,
    Fault_Handler, /* PendSV */
    SysTick_Handler,
};

/* Any fault ends the run with status 3 so the host sees a crash instead of a hang. */
void Fault_Handler(void) { hal_exit(3); }

__attribute__((naked, noreturn)) void Reset_Handler(void)
{
    __asm__ volatile(
        "ldr r0, =0xE000ED88\n\t"
        "ldr r1, [r0]\n\t"
        "orr r1, r1, #(0xF << 20)\n\t"
        "str r1, [r0]\n\t"
        "dsb\n\t"
        "isb\n\t"
        "b reset_c\n\t");
}

__attribute__((noreturn, used)) void reset_c(void)
{
    uint32_t *dst;
    const uint32_t *src;
    uint32_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (dst = &_stack_bottom; (uintptr_t)dst < sp - 4u * STACK_PAINT_MARGIN_WORDS; ++dst) {
        *dst = STACK_PAINT;
    }
    for (src = &_sidata, dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    hal_exit(main());
    for (;;) {
    }
}
