/* Host HAL: stdio files and CLOCK_MONOTONIC nanoseconds. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fw_hal.h"

#define MAX_FILES 5

static FILE *files[MAX_FILES];
static uint64_t t_start;

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

void hal_init(void) { t_start = now_ns(); }

uint64_t hal_ticks(void) { return now_ns() - t_start; }

void hal_spin(uint32_t n)
{
    volatile uint32_t i;
    for (i = 0; i < n; ++i) {
    }
}

int hal_open(const char *name, int mode)
{
    int fd;
    for (fd = 0; fd < MAX_FILES; ++fd) {
        if (!files[fd]) {
            files[fd] = fopen(name, mode ? "wb" : "rb");
            return files[fd] ? fd : -1;
        }
    }
    return -1;
}

uint32_t hal_read(int fd, void *buf, uint32_t len) { return (uint32_t)fread(buf, 1, len, files[fd]); }

int hal_write(int fd, const void *buf, uint32_t len)
{
    return fwrite(buf, 1, len, files[fd]) == len ? 0 : -1;
}

void hal_close(int fd)
{
    fclose(files[fd]);
    files[fd] = 0;
}

void hal_exit(int status) { exit(status); }

uint32_t hal_stack_high_water(void) { return 0; }
