"""``rlmpc export``: a designed controller as self-contained C99.

The exported controller is the library's own C step (``src/rlmpc/_native/controller``, the
code the Python extension runs) over the designed controller's constants
(:func:`rlmpc.control.native.controller_spec`) and DAQP's C sources from the pinned source
distribution, with its licence. Layout of ``DIR``::

    include/rlmpc.h, include/<prefix>controller.h   the API: init / reset / step
    src/rlmpc.c, src/<prefix>controller.c          the step and the constants (hex floats:
                                                   they read back exactly)
    daqp/                                          DAQP's sources and LICENSE
    test/test_controller.c, test/test_vectors.h    a closed loop of the Python controller
    Makefile, CMakeLists.txt, README.md

Memory is static: the constants are ``const`` tables and every mutable byte lives in the
caller's ``<prefix>workspace`` struct (no globals, no malloc, free, printf or stdio in the
controller), so two controllers with different prefixes link into one program (they share
one DAQP build of one precision).

Single precision (``precision="float"``) compiles DAQP with ``DAQP_SINGLE_PRECISION`` and
scales the tolerances the step uses to float's epsilon (:data:`FLOAT_PRIMAL_TOLERANCE`:
DAQP's own defaults, 1e-6 and below, sit at or under float epsilon times the data).
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..control.controller import LMPC
from ..control.native import Spec, controller_spec
from ..control.robust import RobustLMPC
from ..control.step import GUARD_TOLERANCE, ControlStep
from ..errors import ParameterError

__all__ = ["FLOAT_PRIMAL_TOLERANCE", "Precision", "TestVectors", "export_controller",
           "native_sources"]

Precision = Literal["double", "float"]
FLOAT_PRIMAL_TOLERANCE = 1e-5  # DAQP's primal tolerance and the re-check's base in float
_NATIVE = Path(__file__).resolve().parent.parent / "_native"
_PREFIX = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,30}")
# DAQP's own build flags (its setup.py), without PROFILING (no clock on a microcontroller)
DAQP_CFLAGS = "-O3 -fassociative-math -fno-signed-zeros -fno-trapping-math"
STRICT_CFLAGS = "-std=c99 -Wall -Wextra -Werror -pedantic -O3"


def native_sources() -> tuple[Path, Path]:
    """(the step's directory, DAQP's unpacked sources): what an export copies."""
    daqp = _NATIVE / "daqp"
    if not (daqp / "src" / "daqp.c").is_file():
        raise ParameterError(
            "DAQP's C sources are not installed with rlmpc (they are unpacked from DAQP's "
            "source distribution at install time; reinstall rlmpc with network access to the "
            "package index, or set RLMPC_DAQP_SDIST to daqp-VERSION.tar.gz)")
    return _NATIVE / "controller", daqp


class TestVectors:
    """A closed loop of the Python controller: measured errors and what each step returned."""

    __test__ = False  # not a pytest class

    def __init__(self, errors: np.ndarray, steps: list[ControlStep], outputs: int,
                 e0: np.ndarray) -> None:
        self.e0 = e0
        self.errors = errors
        self.outputs = np.array([np.concatenate(
            [s.wheel_speeds, s.feedback] + ([s.nominal_feedback] if outputs > 4 else []))
            for s in steps])
        self.status = np.array([int(s.status) for s in steps])
        self.source = np.array([int(s.source) for s in steps])


def closed_loop_vectors(controller: LMPC | RobustLMPC, e0: np.ndarray, steps: int,
                        seed: int = 0, off_model: bool = True) -> TestVectors:
    """Run ``controller`` (its Python step) on its linear model with disturbances at the
    vertices of D and, with ``off_model``, five steps of eight times larger ones midway (so
    the fallbacks and the re-anchoring are exercised), and record every step."""
    problem = controller.problem
    rng = np.random.default_rng(seed)
    half = problem.disturbance.halfwidths()
    centre = problem.disturbance.center
    model = problem.model
    a_all, b_all = (model.matrices_along(0, steps) if model.time_varying
                    else (np.array([model.matrices[0]] * steps), np.array([model.matrices[1]] * steps)))
    controller.reset(e0)
    e = np.array(e0, dtype=np.float64)
    errors, records = [], []
    for k in range(steps):
        errors.append(e.copy())
        step = controller.step(e)
        records.append(step)
        d = centre + rng.choice([-1.0, 1.0], size=3) * half
        if off_model and steps // 3 <= k < steps // 3 + 5:
            d = d * 8.0  # off the model: leaves the tube
        e = a_all[k] @ e + b_all[k] @ step.feedback + d
    outputs = 4 if not controller.robust else 6
    return TestVectors(np.array(errors), records, outputs, np.array(e0, dtype=np.float64))


def _literal(x: float) -> str:
    if not np.isfinite(x):
        raise ParameterError(f"a constant of the controller is not finite ({x}); the design "
                             "is broken")
    return float(x).hex() if x != 0.0 else "0.0"


def _table(name: str, values: np.ndarray, per_line: int = 4) -> str:
    entries = [_literal(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]
    lines = [", ".join(entries[i:i + per_line]) for i in range(0, len(entries), per_line)]
    body = ",\n    ".join(lines)
    return f"static const c_float {name}[{len(entries)}] = {{\n    {body}\n}};\n"


class _DataWriter:
    """Writes the spec's arrays as tables and its structs as initialisers."""

    def __init__(self) -> None:
        self.tables: list[str] = []
        self.structs: list[str] = []

    def array(self, name: str, values: Any) -> str:
        values = np.asarray(values, dtype=np.float64)
        if values.size == 0:
            return "NULL"
        self.tables.append(_table(name, values))
        return name

    def qp(self, name: str, spec: Spec | None) -> str:
        if spec is None:
            return "NULL"
        head = [f".size = {spec['size']}", f".rows = {spec['rows']}",
                f".params = {spec['params']}", f".windows = {spec['windows']}",
                f".iter_limit = {spec['iter_limit']}",
                f".primal_tol = {_literal(spec['primal_tol'])}"]
        if spec.get("source") is not None:  # a trajectory: windows condensed at the step
            body = ",\n    ".join(head + [f".source = {self.source(f'{name}_source', spec['source'])}"])
        else:
            fields = {key: self.array(f"{name}_{key}", spec[key])
                      for key in ("hessian", "constraints", "lower0", "upper0", "moving_map_t",
                                  "moving_base", "check_map_t", "check_base", "slack")}
            body = ",\n    ".join(head + [f".{key} = {value}" for key, value in fields.items()])
        self.structs.append(f"static const rlmpc_qp_data {name} = {{\n    {body}\n}};\n")
        return f"&{name}"

    def source(self, name: str, spec: Spec) -> str:
        keys = ("a", "b", "input_lower", "input_upper", "jumps", "step_lower", "step_upper",
                "state_lower", "state_upper", "first_normals", "first_lower", "first_upper",
                "input_map", "q", "p", "input_cost")
        fields = [f".samples = {spec['samples']}", f".horizon = {spec['horizon']}",
                  f".first_rows = {spec.get('first_rows', 0)}"] + [
            f".{key} = {self.array(f'{name}_{key}', spec[key]) if key in spec else 'NULL'}"
            for key in keys]
        body = ",\n    ".join(fields)
        self.structs.append(f"static const rlmpc_window_source {name} = {{\n    {body}\n}};\n")
        return f"&{name}"

    def follower(self, name: str, spec: Spec | None) -> str:
        if spec is None:
            return "{NULL, NULL, NULL, NULL, NULL, NULL, NULL}"
        qp = self.qp(f"{name}_qp", spec["qp"])
        relaxed = self.qp(f"{name}_relaxed", spec["relaxed"])
        arrays = [self.array(f"{name}_{key}", spec[key])
                  for key in ("gain", "first", "shift", "emergency_lower", "emergency_upper")]
        return "{" + ", ".join([qp, relaxed, *arrays]) + "}"


def _float_spec(spec: Spec) -> Spec:
    """The spec with the QPs' primal tolerance and re-check slack scaled for float."""
    def scale(qp: Spec | None) -> Spec | None:
        if qp is None:
            return None
        scaled = {**qp, "primal_tol": FLOAT_PRIMAL_TOLERANCE}
        if "slack" in qp:  # a trajectory's windows compute theirs from the tolerance
            scaled["slack"] = qp["slack"] * (FLOAT_PRIMAL_TOLERANCE / qp["primal_tol"])
        return scaled

    def follower(f: Spec | None) -> Spec | None:
        return None if f is None else {**f, "qp": scale(f["qp"]), "relaxed": scale(f["relaxed"])}

    return {**spec, "planner": follower(spec["planner"]), "outside": follower(spec["outside"])}


def _qps(spec: Spec) -> list[Spec | None]:
    """The four QPs in the order rlmpc_init binds them (None: absent)."""
    qps = [spec["planner"]["qp"], spec["planner"]["relaxed"]]
    if spec["outside"] is not None:
        qps += [spec["outside"]["qp"], spec["outside"]["relaxed"]]
    return qps + [None] * (4 - len(qps))


def _storage_sizes(spec: Spec) -> tuple[str, str]:
    """C expressions of the workspace's real and integer entries (rlmpc.h's macros)."""
    present = [qp for qp in _qps(spec) if qp is not None]
    reals = " + ".join(
        f"RLMPC_QP_REALS({qp['size']}, {qp['rows']})" + (
            f" + RLMPC_WINDOW_REALS({qp['size']}, {qp['rows']}, {qp['params']}, "
            f"{qp['source']['horizon']})" if qp.get("source") else "")
        for qp in present)
    ints = " + ".join(f"RLMPC_QP_INTS({qp['size']}, {qp['rows']})" for qp in present)
    return reals, ints


def _controller_header(prefix: str, spec: Spec, reals: str, ints: str, ts: float,
                       kind: str, precision: Precision) -> str:
    guard = f"{prefix.upper()}CONTROLLER_H"
    return f"""/*
 * {prefix}controller: {kind} exported by rlmpc ({precision} precision).
 *
 * Usage (no allocation; the workspace is the caller's, e.g. a static or a stack object):
 *
 *     static {prefix}controller_workspace ws;
 *     {prefix}controller_init(&ws);                      once: binds the constants, sets DAQP up
 *     {prefix}controller_reset(&ws, e0, NULL, 0);        a run: measured error e0, the robot at w_ff
 *     {prefix}controller_step(&ws, e, &result);          every Ts = {ts:g} s: result.outputs[0..1] are the
 *                                           wheel speeds w_l, w_r in rad/s
 *
 * Errors are [e_x m, e_y m, e_theta rad] in the reference's frame (rlmpc's convention).
 * Every function returns RLMPC_OK (0) or a negative enum rlmpc_error.
 */
#ifndef {guard}
#define {guard}

#include <stddef.h>

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {prefix.upper()}CONTROLLER_TS {ts!r}            /* s, the sample time */
#define {prefix.upper()}CONTROLLER_SAMPLES {spec["windows"] if spec["time_varying"] else 0}  /* samples of the reference (0: a constant model) */
#define {prefix.upper()}CONTROLLER_OUTPUTS {spec["outputs"]}  /* entries of rlmpc_step_result.outputs used */

typedef struct {{
    rlmpc_workspace state;
    rlmpc_qp_storage storage[4];
    c_float reals[{reals}];
    int ints[{ints}];
}} {prefix}controller_workspace;

size_t {prefix}controller_workspace_size(void);
int {prefix}controller_init({prefix}controller_workspace *ws);
int {prefix}controller_reset({prefix}controller_workspace *ws, const c_float e0[RLMPC_STATES],
                  const c_float previous[RLMPC_INPUTS], int start);
int {prefix}controller_step({prefix}controller_workspace *ws, const c_float e[RLMPC_STATES],
                 rlmpc_step_result *result);

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""


def _controller_source(prefix: str, spec: Spec) -> str:
    writer = _DataWriter()
    planner = writer.follower("planner", spec["planner"])
    outside = writer.follower("outside", spec["outside"])
    arrays = {key: writer.array(key, spec[key]) if key in spec and spec[key] is not None
              else "NULL"
              for key in ("input_map_t", "plan_map_t", "feedforward", "model_a", "model_b",
                          "ref_map_t", "inner", "gauge", "centre")}
    fields = [
        f".robust = {spec['robust']}", f".time_varying = {spec['time_varying']}",
        f".windows = {spec['windows']}",
        f".steps_limited = {spec['steps_limited']}", f".outputs = {spec['outputs']}",
        f".planner = {planner}", f".outside = {outside}",
        f".input_map_t = {arrays['input_map_t']}", f".plan_map_t = {arrays['plan_map_t']}",
        f".feedforward = {arrays['feedforward']}", f".model_a = {arrays['model_a']}",
        f".model_b = {arrays['model_b']}",
        f".ref_map = {arrays['ref_map_t']}",
        f".wheel_lower = {_literal(spec['wheel_lower'])}",
        f".wheel_upper = {_literal(spec['wheel_upper'])}",
        f".wheel_step = {_literal(spec['wheel_step'])}",
        f".guard_tolerance = {_literal(spec['guard_tolerance'])}",
        f".inner_count = {spec['inner_count']}", f".gauge_count = {spec['gauge_count']}",
        f".inner = {arrays['inner']}", f".gauge = {arrays['gauge']}",
        f".centre = {arrays['centre']}", f".gauge_limit = {_literal(spec['gauge_limit'])}",
    ]
    body = ",\n    ".join(fields)
    def window(q: Spec) -> str:
        if not q.get("source"):
            return "0"
        return (f"RLMPC_WINDOW_REALS({q['size']}, {q['rows']}, {q['params']}, "
                f"{q['source']['horizon']})")

    sizes = ", ".join(f"{{{q['size']}, {q['rows']}, {window(q)}}}" if q is not None
                      else "{0, 0, 0}" for q in _qps(spec))
    return f"""/* The designed controller's constants and the {prefix} API (generated by rlmpc). */
#include "{prefix}controller.h"

{''.join(writer.tables)}
{''.join(writer.structs)}
static const rlmpc_controller_data controller = {{
    {body}
}};

/* (variables, rows, window reals) of the four QPs: the planner's and its relaxed twin, the
   outside follower's and its relaxed twin ({{0, 0, 0}}: none) */
static const int qp_sizes[4][3] = {{{sizes}}};

size_t {prefix}controller_workspace_size(void) {{ return sizeof({prefix}controller_workspace); }}

int {prefix}controller_init({prefix}controller_workspace *ws) {{
    rlmpc_qp_storage *storage[4];
    size_t reals = 0, ints = 0;
    int i;
    for (i = 0; i < 4; ++i) {{
        const int n = qp_sizes[i][0], m = qp_sizes[i][1];
        storage[i] = &ws->storage[i];
        storage[i]->reals = ws->reals + reals;
        storage[i]->ints = ws->ints + ints;
        storage[i]->window = NULL;
        if (n > 0) {{
            reals += (size_t)RLMPC_QP_REALS(n, m);
            ints += (size_t)RLMPC_QP_INTS(n, m);
            if (qp_sizes[i][2] > 0) {{
                storage[i]->window = ws->reals + reals;
                reals += (size_t)qp_sizes[i][2];
            }}
        }}
    }}
    return RLMPC_NAME(init)(&ws->state, &controller, storage);
}}

int {prefix}controller_reset({prefix}controller_workspace *ws, const c_float e0[RLMPC_STATES],
                  const c_float previous[RLMPC_INPUTS], int start) {{
    return RLMPC_NAME(reset)(&ws->state, e0, previous, start);
}}

int {prefix}controller_step({prefix}controller_workspace *ws, const c_float e[RLMPC_STATES],
                 rlmpc_step_result *result) {{
    return RLMPC_NAME(step)(&ws->state, e, result);
}}
"""


def _vectors_header(vectors: TestVectors, rows: int) -> str:
    steps = vectors.errors.shape[0]
    doubles = [
        _table("test_e0", vectors.e0).replace("c_float", "double"),
        _table("test_errors", vectors.errors).replace("c_float", "double"),
        _table("test_outputs", vectors.outputs).replace("c_float", "double"),
    ]
    ints = lambda name, v: (f"static const int {name}[{len(v)}] = {{"  # noqa: E731
                            + ", ".join(str(int(x)) for x in v) + "};\n")
    return ("/* A closed loop of rlmpc's Python controller: the measured errors and what each "
            "step returned. */\n"
            f"#define TEST_STEPS {steps}\n#define TEST_COMPARED {vectors.outputs.shape[1]}\n"
            f"#define TEST_ROWS {rows}\n"
            + "".join(doubles) + ints("test_status", vectors.status)
            + ints("test_source", vectors.source))


_TEST_PROGRAM = r"""/* Replays test_vectors.h through the exported controller: the worst difference of its
   commands from rlmpc's Python controller, and how many statuses and sources differ. Exits
   0 if the worst difference is within TEST_TOLERANCE (compile with -DTEST_TOLERANCE=...). */
#ifndef RLMPC_BOARD
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#endif
#include "PREFIXcontroller.h"
#include "test_vectors.h"

#ifndef TEST_TOLERANCE
#define TEST_TOLERANCE 1e-9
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
        if (PREFIXcontroller_step(&ws, e, &result) != RLMPC_OK) { say("step failed\n"); return 2; }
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

_MAKEFILE = """# Build the exported controller. `make` builds the library and the test program;
# `make check` runs the test vectors; `make shared` builds a shared library (host tests).
CC ?= cc
PRECISION_FLAGS = {precision_flags}
CFLAGS_STRICT = {strict} $(PRECISION_FLAGS) -DRLMPC_PREFIX={prefix}core_
CFLAGS_DAQP = {daqp} $(PRECISION_FLAGS)
INCLUDES = -Iinclude -Idaqp/include -Itest
DAQP_SOURCES = $(wildcard daqp/src/*.c)
OBJECTS = build/rlmpc.o build/window.o build/{prefix}controller.o $(DAQP_SOURCES:daqp/src/%.c=build/daqp_%.o)

all: build/lib{prefix}controller.a build/test_controller

build:
\tmkdir -p build

build/rlmpc.o: src/rlmpc.c | build
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) -c $< -o $@

build/window.o: src/window.c | build
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) -c $< -o $@

build/{prefix}controller.o: src/{prefix}controller.c | build
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) -c $< -o $@

build/daqp_%.o: daqp/src/%.c | build
\t$(CC) $(CFLAGS_DAQP) $(EXTRA_CFLAGS) -Idaqp/include -c $< -o $@

build/lib{prefix}controller.a: $(OBJECTS)
\t$(AR) rcs $@ $^

build/test_controller: test/test_controller.c build/lib{prefix}controller.a
\t$(CC) $(CFLAGS_STRICT) $(EXTRA_CFLAGS) $(INCLUDES) $< build/lib{prefix}controller.a -lm -o $@

shared:
\t$(MAKE) EXTRA_CFLAGS=-fPIC build/lib{prefix}controller.a
\t$(CC) -shared -o build/lib{prefix}controller.so $(OBJECTS) -lm

check: build/test_controller
\t./build/test_controller

clean:
\trm -rf build

.PHONY: all shared check clean
"""

_CMAKE = """cmake_minimum_required(VERSION 3.13)
project({prefix}controller C)
set(CMAKE_C_STANDARD 99)
file(GLOB DAQP_SOURCES daqp/src/*.c)
add_library(daqp_{precision} STATIC ${{DAQP_SOURCES}})
target_include_directories(daqp_{precision} PUBLIC daqp/include)
target_compile_options(daqp_{precision} PRIVATE -O3 -fassociative-math -fno-signed-zeros -fno-trapping-math)
add_library({prefix}controller STATIC src/rlmpc.c src/window.c src/{prefix}controller.c)
target_include_directories({prefix}controller PUBLIC include)
target_compile_definitions({prefix}controller PRIVATE RLMPC_PREFIX={prefix}core_)
target_compile_options({prefix}controller PRIVATE -Wall -Wextra -Werror -pedantic)
target_link_libraries({prefix}controller PUBLIC daqp_{precision} m)
{float_definitions}
add_executable(test_controller test/test_controller.c)
target_include_directories(test_controller PRIVATE test)
target_link_libraries(test_controller {prefix}controller)
"""

_README = """# {prefix}controller

{kind} for the scenario `{scenario}`, exported by rlmpc ({precision} precision).

- `include/{prefix}controller.h`: the API (init, reset, step over a caller-owned workspace).
- `src/`: rlmpc's C step and this controller's constants; `daqp/`: DAQP {daqp_version}
  (MIT licence, `daqp/LICENSE`).
- `make check` builds everything with `{strict}` (DAQP with its own flags) and replays
  `test/test_vectors.h`, a closed loop of rlmpc's Python controller: it prints the worst
  difference of the commands and exits 0 when it is within the test tolerance.
- Cross-compile by setting `CC`, e.g. `make CC=arm-none-eabi-gcc EXTRA_CFLAGS="-mcpu=cortex-m4
  -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard"` (the library; the test program needs a board).

Memory: the constants are `const` tables (flash); `{prefix}controller_workspace` holds every mutable byte
(`{prefix}controller_workspace_size()` bytes). The controller calls no malloc, free, printf or
stdio.
"""


def export_controller(controller: LMPC | RobustLMPC, out_dir: str | os.PathLike[str], *,
                      precision: Precision = "double", prefix: str = "rlmpc_",
                      scenario: str = "(Python API)", test_steps: int = 160,
                      e0: np.ndarray | None = None, off_model: bool = True) -> dict[str, Any]:
    """Write ``controller`` (built with ``native=False``; its arrays are read) as C99
    into ``out_dir`` (module docstring). The directory is written whole or not at all: the
    files go to a temporary sibling that is renamed at the end. ``off_model`` puts five steps
    of eight times D into the test vectors' closed loop (so they exercise the re-anchoring
    and the fallbacks); without it the loop stays on the model (for timing). Returns a
    summary."""
    if controller.native:
        raise ParameterError("export a controller built with native=False: the test vectors "
                             "are its Python step, the reference the C code is checked against")
    if precision not in ("double", "float"):
        raise ParameterError(f"precision must be 'double' or 'float', got {precision!r}")
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise ParameterError(
            f"prefix must be a C identifier of at most 31 characters (letters, digits, _; "
            f"not starting with a digit), got {prefix!r}; e.g. 'robot1_'")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ParameterError(f"--out {out} exists and is not an empty directory; give a new one")
    step_dir, daqp_dir = native_sources()
    spec = controller_spec(controller, GUARD_TOLERANCE)
    if precision == "float":
        spec = _float_spec(spec)
    kind = "robust tube LMPC" if controller.robust else "LMPC"
    start = np.array([-0.10, -0.20, -0.20]) if e0 is None else np.asarray(e0, dtype=np.float64)
    steps = test_steps
    if controller._samples is not None:
        steps = min(steps, controller._samples.windows)
    vectors = closed_loop_vectors(controller, start, steps, off_model=off_model)
    reals, ints = _storage_sizes(spec)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for sub in ("include", "src", "test", "daqp"):
            (staging / sub).mkdir()
        shutil.copy(step_dir / "rlmpc.h", staging / "include" / "rlmpc.h")
        shutil.copy(step_dir / "rlmpc.c", staging / "src" / "rlmpc.c")
        shutil.copy(step_dir / "window.c", staging / "src" / "window.c")
        shutil.copy(step_dir / "window.h", staging / "include" / "window.h")
        shutil.copytree(daqp_dir / "src", staging / "daqp" / "src")
        shutil.copytree(daqp_dir / "include", staging / "daqp" / "include")
        shutil.copy(daqp_dir / "LICENSE", staging / "daqp" / "LICENSE")
        ts = float(controller.problem.model.ts)
        (staging / "include" / f"{prefix}controller.h").write_text(
            _controller_header(prefix, spec, reals, ints, ts, kind, precision))
        (staging / "src" / f"{prefix}controller.c").write_text(_controller_source(prefix, spec))
        (staging / "test" / "test_vectors.h").write_text(
            _vectors_header(vectors, spec["outputs"]))
        (staging / "test" / "test_controller.c").write_text(
            _TEST_PROGRAM.replace("PREFIX", prefix))
        precision_flags = "-DDAQP_SINGLE_PRECISION" if precision == "float" else ""
        (staging / "Makefile").write_text(_MAKEFILE.format(
            prefix=prefix, strict=STRICT_CFLAGS, daqp=DAQP_CFLAGS,
            precision_flags=precision_flags))
        (staging / "CMakeLists.txt").write_text(_CMAKE.format(
            prefix=prefix, precision=precision,
            float_definitions=("add_compile_definitions(DAQP_SINGLE_PRECISION)"
                               if precision == "float" else "")))
        (staging / "README.md").write_text(_README.format(
            prefix=prefix, kind=kind, scenario=scenario, precision=precision,
            daqp_version=(daqp_dir / "VERSION").read_text().strip(), strict=STRICT_CFLAGS,
            ))
        if out.exists():
            out.rmdir()
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return {"out": str(out), "controller": kind, "precision": precision, "prefix": prefix,
            "test_steps": int(steps),
            "windows": spec["windows"], "variables": spec["planner"]["qp"]["size"]}

