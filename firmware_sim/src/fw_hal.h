/*
 * Thin HAL of the flapinv firmware: a free-running tick counter, a calibration spin loop of
 * known instruction count, and file I/O for the recorded inputs and the results (semihosting
 * on the emulated MCUs, stdio on the host). No dynamic memory.
 */
#ifndef FW_HAL_H_
#define FW_HAL_H_

#include <stdint.h>

/* Starts the tick counter. */
void hal_init(void);
/* Ticks since hal_init: SysTick (with wrap count) on Cortex-M, nanoseconds on the host. */
uint64_t hal_ticks(void);
/* Executes exactly 2 * n instructions (subs + bne per iteration) on Cortex-M; busy loop on the host. */
void hal_spin(uint32_t n);
/* Opens a file of the run directory; mode 0 = read binary, 1 = write binary. Returns a handle or -1. */
int hal_open(const char *name, int mode);
/* Reads up to len bytes; returns the number read. */
uint32_t hal_read(int fd, void *buf, uint32_t len);
/* Writes len bytes; returns 0 on success. */
int hal_write(int fd, const void *buf, uint32_t len);
void hal_close(int fd);
/* Ends the program with an exit status (semihosting SYS_EXIT_EXTENDED on Cortex-M). */
void hal_exit(int status);
/* Lowest address of the stack region reached so far minus the stack top (bytes), 0 if unknown. */
uint32_t hal_stack_high_water(void);

#endif /* FW_HAL_H_ */
