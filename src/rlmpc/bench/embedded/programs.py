"""The timing programs the peers' generated code runs in, on the host and on the board.

Every program replays the same recorded closed loop (:class:`~.replay.Replay`: the paper's
160 steps of robust LMPC on its linear model) ``REPEAT`` times, times each step with the
clock of its platform (``clock_gettime`` in ns on the host, ``board_cycles()`` ticks on the
board), keeps each step's fastest repeat and prints one line::

    worst W failures F iterations I ticks T median_ticks M

W is the largest difference of the program's inputs from the expected ones of the replay
(``%.17g`` on the host; the bit pattern in hex on the board), F the solves that did not
report success, I the solver's iterations summed over the first pass, T the ticks of all
steps and M the median over the steps of each step's fastest repeat: the same statistic as
the exported controller's test program (``median_ticks``).

The sources are kept here as text (written next to the generated code at build time), so
nothing of a peer's code is part of rlmpc.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["CVXPYGEN_LOOP", "HARNESS_H", "TINYMPC_LOOP", "LoopReport", "c_table",
           "parse_report"]

HARNESS_H = r"""/* Clock, output and the median of the fastest repeats (host and board). */
#ifndef EMBEDDED_HARNESS_H
#define EMBEDDED_HARNESS_H
#ifndef REPEAT
#define REPEAT 1
#endif
#ifdef RLMPC_BOARD
#include "board_io.h"
static void say(const char *s) { board_write(s); }
static void say_real(double x) { board_write_hex_double(x); }
static void say_int(long x) { board_write_int(x); }
static unsigned long long ticks(void) { return board_cycles(); }
static void start_ticks(void) { board_cycles_start(); }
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
static void start_ticks(void) {}
#endif

static unsigned long long fastest[REPLAY_STEPS]; /* per step, the fastest of the repeats */

static void say_count(unsigned long long v) { /* in decimal, whatever the width of long */
    char digits[24];
    char *p = digits + sizeof digits;
    *--p = '\0';
    do {
        *--p = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    say(p);
}

static void keep(int repeat, int k, unsigned long long elapsed) {
    if (repeat == 0 || elapsed < fastest[k]) fastest[k] = elapsed;
}

static void note(double *worst, double value, double expected) {
    double d = value - expected;
    if (d < 0) d = -d;
    if (!(d <= *worst)) *worst = d; /* a NaN makes the worst NaN */
}

static void report(double worst, int failures, long iterations, unsigned long long total) {
    int i, j;
    for (i = 1; i < REPLAY_STEPS; ++i) { /* insertion sort: the median of fastest[] */
        const unsigned long long v = fastest[i];
        for (j = i; j > 0 && fastest[j - 1] > v; --j) fastest[j] = fastest[j - 1];
        fastest[j] = v;
    }
    say("worst "); say_real(worst);
    say(" failures "); say_int(failures);
    say(" iterations "); say_int(iterations);
    say(" ticks "); say_count(total);
    say(" median_ticks "); say_count(fastest[REPLAY_STEPS / 2]);
    say("\n");
}
#endif
"""

CVXPYGEN_LOOP = r"""/* CVXPYgen's generated QP inside the plain tube law (Eqs. 14-15), on the
   replay: e_bar(0) = e(0); each step solves the QP from e_bar, u_bar = first rows of L eta,
   u = u_bar + K (e - e_bar), e_bar+ = A e_bar + B u_bar. Compared: u and u_bar. */
#ifndef RLMPC_BOARD
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif
#include "cpg_workspace.h"
#include "cpg_solve.h"
#include "osqp.h"
#include "workspace.h"
#include "replay.h"
#include "peer_law.h"
#include "harness.h"

int main(void) {
    cpg_float e_bar[3], next[3], e[3], u_bar[2], u[2];
    unsigned long long start, total = 0;
    double worst = 0;
    int repeat, k, i, j, failures = 0;
    long iterations = 0;
    cpg_set_solver_eps_abs((cpg_float)PEER_EPS);
    cpg_set_solver_eps_rel((cpg_float)PEER_EPS);
    cpg_set_solver_max_iter(PEER_MAX_ITER);
    start_ticks();
    for (repeat = 0; repeat < REPEAT; ++repeat) {
        for (i = 0; i < 3; ++i) e_bar[i] = (cpg_float)replay_e0[i];
        for (k = 0; k < REPLAY_STEPS; ++k) {
            for (i = 0; i < 3; ++i) e[i] = (cpg_float)replay_errors[3 * k + i];
            start = ticks();
            for (i = 0; i < 3; ++i) cpg_update_e_bar(i, e_bar[i]);
            cpg_solve();
            for (i = 0; i < 2; ++i) {
                u_bar[i] = 0;
                for (j = 0; j < PEER_SIZE; ++j)
                    u_bar[i] += (cpg_float)law_first[i * PEER_SIZE + j] * CPG_Result.prim->eta[j];
                u[i] = u_bar[i];
                for (j = 0; j < 3; ++j) u[i] += (cpg_float)law_gain[3 * i + j] * (e[j] - e_bar[j]);
            }
            for (i = 0; i < 3; ++i) {
                next[i] = 0;
                for (j = 0; j < 3; ++j) next[i] += (cpg_float)law_a[3 * i + j] * e_bar[j];
                for (j = 0; j < 2; ++j) next[i] += (cpg_float)law_b[2 * i + j] * u_bar[j];
            }
            for (i = 0; i < 3; ++i) e_bar[i] = next[i];
            start = ticks() - start;
            total += start;
            keep(repeat, k, start);
            if (repeat == 0) {
                failures += solver.info->status_val != OSQP_SOLVED;
                iterations += solver.info->iter;
                for (i = 0; i < 2; ++i) {
                    note(&worst, (double)u[i], replay_expected[4 * k + i]);
                    note(&worst, (double)u_bar[i], replay_expected[4 * k + 2 + i]);
                }
            }
        }
    }
    report(worst, failures, iterations, total);
    return 0;
}
"""

TINYMPC_LOOP = r"""/* TinyMPC's generated solver on the replay: x0 = e (standard MPC: no tube),
   solve, u = the first input. Compared: u with the expected (our standard MPC's first
   input at e). */
#include <tinympc/tiny_api.hpp>
#include <tinympc/tiny_data.hpp>
#include "replay.h"
#include "harness.h"

#ifdef RLMPC_BOARD
/* The board links without the C runtime's start files, which define this handle of
   __cxa_atexit (global destructors, which never run here). */
extern "C" { void *__dso_handle = &__dso_handle; }
#endif

int main(void) {
    tinyVector x0(3);
    unsigned long long start, total = 0;
    double worst = 0;
    int repeat, k, i, failures = 0;
    long iterations = 0;
    start_ticks();
    for (repeat = 0; repeat < REPEAT; ++repeat) {
        for (k = 0; k < REPLAY_STEPS; ++k) {
            start = ticks();
            for (i = 0; i < 3; ++i) x0(i) = (tinytype)replay_errors[3 * k + i];
            tiny_set_x0(&tiny_solver, x0);
            tiny_solve(&tiny_solver);
            const tinytype u0 = tiny_solver.solution->u(0, 0), u1 = tiny_solver.solution->u(1, 0);
            start = ticks() - start;
            total += start;
            keep(repeat, k, start);
            if (repeat == 0) {
                failures += tiny_solver.solution->solved ? 0 : 1;
                iterations += tiny_solver.solution->iter;
                note(&worst, (double)u0, replay_expected[2 * k]);
                note(&worst, (double)u1, replay_expected[2 * k + 1]);
            }
        }
    }
    report(worst, failures, iterations, total);
    return 0;
}
"""


def c_table(name: str, values: Sequence[float] | np.ndarray, kind: str = "double") -> str:
    """A ``static const`` table of hex-float literals (they read back exactly)."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(flat)):
        raise ValueError(f"{name} has a value that is not finite")
    entries = [float(v).hex() if v != 0.0 else "0.0" for v in flat]
    lines = [", ".join(entries[i:i + 4]) for i in range(0, len(entries), 4)]
    body = ",\n    ".join(lines)
    return f"static const {kind} {name}[{len(entries)}] = {{\n    {body}\n}};\n"


@dataclass(frozen=True)
class LoopReport:
    """The line a timing program printed, read back."""

    worst: float
    failures: int
    iterations: int
    ticks: int
    median_ticks: int


_LINE = re.compile(r"worst (\S+) failures (\d+) iterations (\d+) ticks (\d+) median_ticks (\d+)")


def parse_report(stdout: str, hexadecimal: bool) -> LoopReport | None:
    """The program's report, or None if it printed none (``hexadecimal``: the board's)."""
    found = _LINE.search(stdout)
    if found is None:
        return None
    text = found.group(1)
    value = struct.unpack(">d", bytes.fromhex(text))[0] if hexadecimal else float(text)
    return LoopReport(value, int(found.group(2)), int(found.group(3)), int(found.group(4)),
                      int(found.group(5)))
