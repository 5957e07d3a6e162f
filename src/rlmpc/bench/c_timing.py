"""The C a timed benchmark program opens with: a monotonic clock in seconds and the order
of doubles for ``qsort`` (each program prints medians over its calls of their fastest
repeats). Written once for the floor's and the exported pair's programs."""

from __future__ import annotations

__all__ = ["TIMING_C"]

TIMING_C = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int by_value(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}
"""
