"""The build files, the test program and the README that ``rlmpc export`` writes.

Each is a template filled by :func:`rlmpc.export.codegen.export_controller`; every command
the README shows is written as one line of a ``sh`` block, run from the export's folder, and
``tests/test_export_hardening.py`` runs each of them as written.

Build folders: ``make`` writes into ``$(BUILD)`` (default ``build``), ``make shared`` its
position-independent objects into ``$(BUILD)/pic`` (never the static library's objects), so
a cross build (``BUILD=build/cortex-m4``) and a host build never share an object.
"""

from __future__ import annotations

__all__ = ["CMAKE", "CROSS_FLAGS", "MAKEFILE", "README", "STREAMING_README", "TEST_PROGRAM"]

# The Cortex-M4F's flags of the README's cross build (rlmpc.export.board.TARGET_CFLAGS).
CROSS_FLAGS = "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard"

TEST_PROGRAM = r"""/* Replays test_vectors.h through the exported controller: the worst difference of its
   commands from rlmpc's Python controller, and how many statuses and sources differ. Exits
   0 if the worst difference is within TEST_TOLERANCE (test_vectors.h states it and why;
   compile with -DTEST_TOLERANCE=... to use another). */
#ifndef RLMPC_BOARD
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif
#include "PREFIXcontroller.h"
#include "test_vectors.h"
#ifdef RLMPC_DISPATCH_AVX /* a host build asking for the native step's AVX window kernels */
#include "window_ldp.h"
#endif

#ifndef TEST_REPEAT
#define TEST_REPEAT 1 /* replays of the closed loop (for timing) */
#endif

#ifdef RLMPC_BOARD
#include "board_io.h"
static void say(const char *s) { board_write(s); }
static void say_real(double x) { board_write_hex_double(x); }
static void say_int(long x) { board_write_int(x); }
static unsigned long long ticks(void) { return board_cycles(); }
#else
#include <stdio.h>
#include <time.h>
static void say(const char *s) { fputs(s, stdout); }
static void say_real(double x) { printf("%.17g", x); }
static void say_int(long x) { printf("%ld", x); }
static unsigned long long ticks(void) { /* ns */
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (unsigned long long)t.tv_sec * 1000000000ULL + (unsigned long long)t.tv_nsec;
}
#endif

static PREFIXcontroller_workspace ws;
static unsigned long long fastest[TEST_STEPS]; /* per step, the fastest of the repeats */

#ifdef TEST_STREAMING
static c_float preview[TEST_PREVIEW * RLMPC_REFERENCE_WIDTH];

/* Step k with the preview rows k..k+TEST_PREVIEW-1 of the reference (a streaming export). */
static int step(int k, const c_float *e, rlmpc_step_result *result) {
    int i;
    for (i = 0; i < TEST_PREVIEW * RLMPC_REFERENCE_WIDTH; ++i)
        preview[i] = (c_float)test_reference[k * RLMPC_REFERENCE_WIDTH + i];
    return PREFIXcontroller_step_preview(&ws, e, preview, TEST_PREVIEW, result);
}
#else
static int step(int k, const c_float *e, rlmpc_step_result *result) {
    (void)k;
    return PREFIXcontroller_step(&ws, e, result);
}
#endif

/* The median of fastest[] (sorted in place). */
static unsigned long long median_ticks(void) {
    int i, j;
    for (i = 1; i < TEST_STEPS; ++i) {
        const unsigned long long v = fastest[i];
        for (j = i; j > 0 && fastest[j - 1] > v; --j) fastest[j] = fastest[j - 1];
        fastest[j] = v;
    }
    return fastest[TEST_STEPS / 2];
}

int main(void) {
    rlmpc_step_result result;
    c_float e[RLMPC_STATES];
    double worst = 0;
    int k, i, repeat, status_differs = 0, source_differs = 0;
    unsigned long long start, total = 0;
#ifdef RLMPC_DISPATCH_AVX
    RLMPC_NAME(window_ldp_use_avx)(1); /* where the processor runs AVX */
#endif
    if (PREFIXcontroller_init(&ws) != RLMPC_OK) { say("init failed\n"); return 2; }
#ifdef RLMPC_BOARD
    board_cycles_start();
#endif
    for (repeat = 0; repeat < TEST_REPEAT; ++repeat) {
    for (i = 0; i < RLMPC_STATES; ++i) e[i] = (c_float)test_e0[i];
    if (PREFIXcontroller_reset(&ws, e, NULL, 0) != RLMPC_OK) { say("reset failed\n"); return 2; }
    for (k = 0; k < TEST_STEPS; ++k) {
        for (i = 0; i < RLMPC_STATES; ++i) e[i] = (c_float)test_errors[k * RLMPC_STATES + i];
        start = ticks();
        if (step(k, e, &result) != RLMPC_OK) { say("step failed\n"); return 2; }
        start = ticks() - start;
        total += start;
        if (repeat == 0 || start < fastest[k]) fastest[k] = start;
        for (i = 0; i < TEST_COMPARED; ++i) {
            double d = (double)result.outputs[i] - test_outputs[k * TEST_COMPARED + i];
            if (d < 0) d = -d;
            if (!(d <= worst)) worst = d;
        }
        status_differs += result.status != test_status[k];
        source_differs += result.source != test_source[k];
    }
    }
    say("worst "); say_real(worst);
    say(" status_differs "); say_int(status_differs);
    say(" source_differs "); say_int(source_differs);
    say(" ticks "); say_int((long)total);
    say(" median_ticks "); say_int((long)median_ticks());
    say("\n");
    return worst <= TEST_TOLERANCE ? 0 : 1;
}
"""

MAKEFILE = """# Build the exported controller. `make` builds the library and the test program;
# `make check` runs the test vectors; `make lib` builds the library alone (a cross build:
# set CC, AR, EXTRA_CFLAGS and a BUILD folder of its own); `make shared` builds a shared
# library from position-independent objects of its own ($(BUILD)/pic).
CC ?= cc
AR ?= ar
BUILD ?= build
PRECISION_FLAGS = {precision_flags}
CFLAGS_STRICT = {strict} $(PRECISION_FLAGS) -DRLMPC_PREFIX={prefix}core_
CFLAGS_DAQP = {daqp} $(PRECISION_FLAGS)
INCLUDES = -Iinclude -Idaqp/include -Itest
CORE = rlmpc window window_ldp sample_model funnel {prefix}controller
DAQP = $(notdir $(basename $(wildcard daqp/src/*.c)))
OBJECTS = $(CORE:%=$(BUILD)/core_%.o) $(DAQP:%=$(BUILD)/daqp_%.o)
PIC_OBJECTS = $(CORE:%=$(BUILD)/pic/core_%.o) $(DAQP:%=$(BUILD)/pic/daqp_%.o)

all: $(BUILD)/lib{prefix}controller.a $(BUILD)/test_controller

lib: $(BUILD)/lib{prefix}controller.a

$(BUILD)/core_%.o: src/%.c
\t@mkdir -p $(@D)
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) -c $< -o $@

$(BUILD)/daqp_%.o: daqp/src/%.c
\t@mkdir -p $(@D)
\t$(CC) $(CFLAGS_DAQP) $(EXTRA_CFLAGS) -Idaqp/include -c $< -o $@

$(BUILD)/pic/core_%.o: src/%.c
\t@mkdir -p $(@D)
\t$(CC) $(CFLAGS_STRICT) -fPIC $(EXTRA_CFLAGS) $(INCLUDES) -c $< -o $@

$(BUILD)/pic/daqp_%.o: daqp/src/%.c
\t@mkdir -p $(@D)
\t$(CC) $(CFLAGS_DAQP) -fPIC $(EXTRA_CFLAGS) -Idaqp/include -c $< -o $@

$(BUILD)/lib{prefix}controller.a: $(OBJECTS)
\t$(AR) rcs $@ $^

$(BUILD)/test_controller: test/test_controller.c $(BUILD)/lib{prefix}controller.a
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) $< $(BUILD)/lib{prefix}controller.a -lm -o $@

$(BUILD)/lib{prefix}controller.so: $(PIC_OBJECTS)
\t$(CC) -shared $(EXTRA_CFLAGS) -o $@ $^ -lm

shared: $(BUILD)/lib{prefix}controller.so

check: $(BUILD)/test_controller
\t./$(BUILD)/test_controller

clean:
\trm -rf $(BUILD)

.PHONY: all lib shared check clean
"""

# Targets: {prefix}controller (the library), daqp_{precision} (DAQP) and
# {prefix}test_controller (the test program): the prefix is part of both names of ours, so no
# prefix makes two of them one.
CMAKE = """cmake_minimum_required(VERSION 3.13)
project({prefix}controller C)
set(CMAKE_C_STANDARD 99)
{float_definitions}
file(GLOB DAQP_SOURCES daqp/src/*.c)
if(NOT TARGET daqp_{precision})
  add_library(daqp_{precision} STATIC ${{DAQP_SOURCES}})
  target_include_directories(daqp_{precision} PUBLIC daqp/include)
  target_compile_options(daqp_{precision} PRIVATE {daqp})
endif()
add_library({prefix}controller STATIC src/rlmpc.c src/window.c src/window_ldp.c src/sample_model.c
            src/funnel.c src/{prefix}controller.c)
target_include_directories({prefix}controller PUBLIC include)
target_compile_definitions({prefix}controller PRIVATE RLMPC_PREFIX={prefix}core_)
target_compile_options({prefix}controller PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries({prefix}controller PUBLIC daqp_{precision} m)
add_executable({prefix}test_controller test/test_controller.c)
target_include_directories({prefix}test_controller PRIVATE test)
target_link_libraries({prefix}test_controller {prefix}controller)
"""

README = """# {prefix}controller

{kind} for the scenario `{scenario}`, exported by rlmpc ({precision} precision).

- `include/{prefix}controller.h`: the API (init, reset, step over a caller-owned workspace).
- `src/`: rlmpc's C step and this controller's constants; `daqp/`: DAQP {daqp_version}
  (MIT licence, `daqp/LICENSE`).
- `test/test_vectors.h`: a closed loop of rlmpc's Python controller ({steps} steps).

Every command below runs as written from this folder.

Build everything with `{strict}` (DAQP with its own flags) and replay the test vectors: the
program prints the worst difference of the commands from rlmpc's and exits 0 when it is
within the test tolerance:

```sh
make check
```

The shared library, from position-independent objects of its own (`build/pic`):

```sh
make shared
```

Cross-compile the library for a Cortex-M4F into a build folder of its own (the test
program needs a clock and a console, so it is left to the board's own harness):

```sh
make BUILD=build/cortex-m4 CC=arm-none-eabi-gcc AR=arm-none-eabi-ar EXTRA_CFLAGS="{cross}" lib
```

With CMake (targets `{prefix}controller`, `daqp_{precision}` and `{prefix}test_controller`):

```sh
cmake -S . -B build/cmake
cmake --build build/cmake
./build/cmake/{prefix}test_controller
```

Test tolerance: {tolerance_text}

Memory: the constants are `const` tables ({constant_bytes} of flash; about {flash} with the
code); `{prefix}controller_workspace` holds every mutable byte
(`{prefix}controller_workspace_size()` bytes). It points into itself, so do not copy it:
initialise each workspace with `{prefix}controller_init`. The controller calls no malloc,
free, printf or stdio.
{streaming_text}"""

STREAMING_README = """
Streaming: this controller stores no reference. Each step takes the reference preview,
LinearMPC.jl's convention: the next `{upper}CONTROLLER_PREVIEW` = {preview} samples of the
reference from the sample the step is for, each `[v_r m/s, omega_r rad/s, w_ff_l rad/s,
w_ff_r rad/s]` (row after row, one row every Ts, w_ff the feedforward wheel speeds under
nominal slip):

    {prefix}controller_reset(&ws, e0, NULL, 0);
    {prefix}controller_step_preview(&ws, e, preview, {upper}CONTROLLER_PREVIEW, &result);

The step reads the preview while it runs and keeps no pointer to it, so a path of any length
runs in the workspace's fixed memory. A NULL preview, fewer than
`{upper}CONTROLLER_PREVIEW` samples or a value that is not finite returns
`RLMPC_ERROR_PREVIEW` and changes nothing; a NULL `e` or `result` returns
`RLMPC_ERROR_ARGUMENT`; `{prefix}controller_step` returns `RLMPC_ERROR_PREVIEW` here. The test
program replays its vectors through previews of the Python controller's reference.
"""
