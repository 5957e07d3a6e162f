"""``rlmpc export``: a designed controller as self-contained C99.

The exported controller is the library's own C step (``src/rlmpc/_native/controller``, the
code the Python extension runs) over the designed controller's constants
(the controller's :attr:`~rlmpc.control.controller.ControllerBase.design`, written by walking
its field table: designated initialisers throughout) and DAQP's C sources from the pinned source
distribution, with its licence. Layout of ``DIR``::

    include/rlmpc.h, include/rlmpc_fields.h,      the API: init / reset / step, the
    include/<prefix>controller.h                   structs' fields (generated)
    src/rlmpc.c, src/<prefix>controller.c          the step and the constants (hex floats:
                                                   they read back exactly)
    daqp/                                          DAQP's sources and LICENSE
    test/test_controller.c, test/test_vectors.h    a closed loop of the Python controller
    Makefile, CMakeLists.txt, README.md            (rlmpc.export.templates)

Memory is static: the constants are ``const`` tables and every mutable byte lives in the
caller's ``<prefix>workspace`` struct (no globals, no malloc, free, printf or stdio in the
controller), so two controllers with different prefixes link into one program (they share
one DAQP build of one precision).

Before anything is written the arguments and the designed controller are checked
(:mod:`rlmpc.export.checks`: the C step's sizes, the conditioning where C and Python agree,
the flash budget); constant tables past :data:`~rlmpc.limits.LARGE_EXPORT_BYTES` are
reported with their size. The folder is written whole or not at all: into a short staging
name beside it (``.rlmpc-XXXXXXXX``), renamed at the end, removed on any error, Ctrl-C or
SIGTERM; its modes are the ordinary ones (the umask's).

Single precision (``precision="float"``) compiles DAQP with ``DAQP_SINGLE_PRECISION`` and
scales the tolerances the step uses to float's epsilon (:data:`FLOAT_PRIMAL_TOLERANCE`:
DAQP's own defaults, 1e-6 and below, sit at or under float epsilon times the data), the
command guard's and ``make check``'s tolerances included (:mod:`rlmpc.export.checks`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import secrets
import shutil
import signal
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import IO, Any

import numpy as np

from .. import limits
from ..control.controller import LMPC
from ..control.design import ControllerDesign, QPDesign, scaled_tolerances, streaming_design
from ..control.layout import layout
from ..control.robust import RobustLMPC
from ..control.sample_model import REFERENCE_WIDTH
from ..control.step import GUARD_TOLERANCE, ControlStep
from ..errors import ParameterError
from . import templates
from .checks import (
    FLOAT_PRIMAL_TOLERANCE,
    ExportSize,
    Precision,
    check_arguments,
    check_design,
    guard_tolerance,
    test_tolerance,
)

__all__ = ["CONTROLLER_HEADERS", "CONTROLLER_SOURCES", "FLOAT_PRIMAL_TOLERANCE", "Precision",
           "TestVectors", "export_controller", "native_sources"]

# The controller's C files an export carries (from _native/controller): the sources go to
# src/, the headers to include/. Every build of an export (its Makefile and CMakeLists, the
# board programs, the embedded benchmark) compiles CONTROLLER_SOURCES and the export's own
# <prefix>controller.c.
CONTROLLER_SOURCES = ("rlmpc.c", "window.c", "window_ldp.c", "sample_model.c", "funnel.c")
CONTROLLER_HEADERS = ("rlmpc.h", "rlmpc_fields.h", "window.h", "window_ldp.h", "sample_model.h",
                      "funnel.h")

_NATIVE = Path(__file__).resolve().parent.parent / "_native"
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


def _table(name: str, values: np.ndarray, per_line: int = 4, kind: str = "c_float") -> str:
    entries = [_literal(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]
    lines = [", ".join(entries[i:i + per_line]) for i in range(0, len(entries), per_line)]
    body = ",\n    ".join(lines)
    return f"static const {kind} {name}[{len(entries)}] = {{\n    {body}\n}};\n"


def _write_table(out: IO[str], name: str, values: np.ndarray, per_line: int = 4) -> None:
    """:func:`_table` written a few thousand lines at a time (a long path's tables are large:
    never the whole text in memory at once)."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    out.write(f"static const c_float {name}[{flat.size}] = {{\n")
    chunk = 4096 * per_line
    for start in range(0, flat.size, chunk):
        part = [_literal(v) for v in flat[start:start + chunk]]
        lines = [", ".join(part[i:i + per_line]) for i in range(0, len(part), per_line)]
        last = start + chunk >= flat.size
        out.write("    " + ",\n    ".join(lines) + ("\n" if last else ",\n"))
    out.write("};\n")


class _DataWriter:
    """Writes a design value's arrays as tables into ``out`` and keeps its structs'
    designated initialisers (written after the tables they point to), walking the field
    table of :mod:`rlmpc.control.layout` (the one ``rlmpc.h`` declares its structs with)."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self.structs: list[str] = []

    def array(self, name: str, values: np.ndarray | None) -> str:
        if values is None or values.size == 0:
            return "NULL"
        _write_table(self.out, name, values)
        return name

    def fields(self, name: str, value: Any, indent: str = "    ") -> str:
        """The designated initialisers of ``value``'s fields, its arrays and child structs
        written first (under names ``<name>_<field>``)."""
        parts = []
        for f in layout(type(value)):
            got = getattr(value, f.name)
            child = f"{name}_{f.name}" if name else f.name
            if f.kind == "int":
                parts.append(f".{f.name} = {got}")
            elif f.kind == "real":
                parts.append(f".{f.name} = {_literal(got)}")
            elif f.kind == "array":
                parts.append(f".{f.name} = {self.array(child, got)}")
            elif f.kind == "pointer":
                parts.append(f".{f.name} = {self.pointer(child, got)}")
            elif got is not None:  # embedded; an absent one is the zero struct
                inner = self.fields(child, got, indent + "    ")
                parts.append(f".{f.name} = {{\n{indent}    {inner}\n{indent}}}")
        return f",\n{indent}".join(parts)

    def pointer(self, name: str, value: Any) -> str:
        if value is None:
            return "NULL"
        body = self.fields(name, value)
        self.structs.append(f"static const {value.C_NAME} {name} = {{\n    {body}\n}};\n")
        return f"&{name}"


def _storage_sizes(design: ControllerDesign) -> tuple[str, str]:
    """C expressions of the workspace's real and integer entries (rlmpc.h's macros)."""
    present = [qp for qp in design.qps() if qp is not None]
    reals = " + ".join(
        f"RLMPC_QP_REALS({qp.size}, {qp.rows})" + (
            f" + RLMPC_WINDOW_REALS({qp.size}, {qp.rows}, {qp.source.horizon})"
            if qp.source is not None else "")
        for qp in present)
    ints = " + ".join(f"RLMPC_QP_INTS({qp.size}, {qp.rows})" for qp in present)
    return reals, ints


def _streaming_usage(prefix: str, design: ControllerDesign, ts: float) -> str:
    """The header's usage lines of a streaming controller (empty for a stored reference)."""
    if not design.streaming:
        return ""
    source = design.planner.qp.source
    assert source is not None  # a trajectory's QP
    return f"""
 * Streaming: this controller stores no reference. Each step is given the reference preview,
 * LinearMPC.jl's convention: the samples k, k+1, ..., k+{source.horizon - 1} of the reference from the
 * sample the step is for ({prefix.upper()}CONTROLLER_PREVIEW = Np samples; more may be passed, the
 * rest is not read), each [v_r m/s, omega_r rad/s, w_ff_l rad/s, w_ff_r rad/s], row after
 * row, sampled every Ts = {ts:g} s with w_ff the feedforward wheel speeds under nominal slip:
 *
 *     c_float preview[{prefix.upper()}CONTROLLER_PREVIEW * RLMPC_REFERENCE_WIDTH];
 *     {prefix}controller_reset(&ws, e0, NULL, 0);        start 0: the first preview's sample
 *     {prefix}controller_step_preview(&ws, e, preview, {prefix.upper()}CONTROLLER_PREVIEW, &result);
 *
 * The step reads the preview while it runs and keeps no pointer to it, so a path of any length
 * runs in the workspace's fixed memory. It returns RLMPC_ERROR_PREVIEW (nothing changed) for a
 * NULL preview, fewer than {prefix.upper()}CONTROLLER_PREVIEW samples or a value that is not
 * finite, RLMPC_ERROR_ARGUMENT for a NULL e or result; {prefix}controller_step returns
 * RLMPC_ERROR_PREVIEW on this controller.
 *"""


def _controller_header(prefix: str, design: ControllerDesign, reals: str, ints: str, ts: float,
                       kind: str, precision: Precision) -> str:
    guard = f"{prefix.upper()}CONTROLLER_H"
    preview = (f"\n#define {prefix.upper()}CONTROLLER_PREVIEW {design.planner.qp.source.horizon}"
               "  /* reference samples a streaming step reads */"
               if design.streaming and design.planner.qp.source is not None else "")
    streaming_api = (f"\nint {prefix}controller_step_preview({prefix}controller_workspace *ws, "
                     "const c_float e[RLMPC_STATES],\n                         const c_float "
                     "*preview, int count, rlmpc_step_result *result);"
                     if design.streaming else "")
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
 *{_streaming_usage(prefix, design, ts)}
 * Errors are e = [e_x m, e_y m, e_theta rad] = R(theta) (q_r - q), the reference pose q_r
 * seen from the robot's pose q = [x, y, theta] in the robot's frame (rlmpc's convention, the
 * paper's Eq. 4), e_theta wrapped into [-pi, pi).
 * Every function returns RLMPC_OK (0) or a negative enum rlmpc_error; a workspace that was
 * never initialised (e.g. a zero-filled static) returns RLMPC_ERROR_NOT_READY.
 * The workspace points into itself: do not copy it (memcpy, struct assignment); a copy
 * would write into the original's arrays. Initialise each workspace with _init instead.
 */
#ifndef {guard}
#define {guard}

#include <stddef.h>

#include "rlmpc.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {prefix.upper()}CONTROLLER_TS {ts!r}            /* s, the sample time */
#define {prefix.upper()}CONTROLLER_SAMPLES {design.windows if design.time_varying and not design.streaming else 0}  /* samples of the stored reference (0: a constant model, or streaming) */
#define {prefix.upper()}CONTROLLER_OUTPUTS {design.outputs}  /* entries of rlmpc_step_result.outputs used */{preview}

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
                 rlmpc_step_result *result);{streaming_api}

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""


def _write_controller_source(out: IO[str], prefix: str, design: ControllerDesign) -> None:
    out.write(f"/* The designed controller's constants and the {prefix} API (generated by "
              f"rlmpc). */\n#include \"{prefix}controller.h\"\n\n")
    writer = _DataWriter(out)
    body = writer.fields("", design)

    def window(q: QPDesign) -> str:
        if q.source is None:
            return "0"
        return f"RLMPC_WINDOW_REALS({q.size}, {q.rows}, {q.source.horizon})"

    sizes = ", ".join(f"{{{q.size}, {q.rows}, {window(q)}}}" if q is not None
                      else "{0, 0, 0}" for q in design.qps())
    out.write(f"""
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
""")
    if design.streaming:
        out.write(f"""
int {prefix}controller_step_preview({prefix}controller_workspace *ws, const c_float e[RLMPC_STATES],
                         const c_float *preview, int count, rlmpc_step_result *result) {{
    return RLMPC_NAME(step_preview)(&ws->state, e, preview, count, result);
}}
""")


def _ints(name: str, values: np.ndarray) -> str:
    return (f"static const int {name}[{len(values)}] = {{"
            + ", ".join(str(int(x)) for x in values) + "};\n")


def _vectors_header(vectors: TestVectors, rows: int, tolerance: float, why: str,
                    preview: np.ndarray | None = None) -> str:
    """The test vectors; ``preview`` (a streaming controller): the reference samples the
    steps' previews are taken from, (steps + Np - 1) x 4."""
    steps = vectors.errors.shape[0]
    doubles = [_table("test_e0", vectors.e0, kind="double"),
               _table("test_errors", vectors.errors, kind="double"),
               _table("test_outputs", vectors.outputs, kind="double")]
    streaming = ""
    if preview is not None:
        streaming = ("/* streaming: step k's preview is rows k..k+TEST_PREVIEW-1 of "
                     "test_reference */\n"
                     f"#define TEST_STREAMING 1\n#define TEST_PREVIEW "
                     f"{preview.shape[0] - steps + 1}\n")
        doubles.append(_table("test_reference", preview, kind="double"))
    return ("/* A closed loop of rlmpc's Python controller: the measured errors and what each "
            "step returned. */\n" + streaming +
            f"#define TEST_STEPS {steps}\n#define TEST_COMPARED {vectors.outputs.shape[1]}\n"
            f"#define TEST_ROWS {rows}\n"
            f"/* rad/s: {why} */\n"
            f"#ifndef TEST_TOLERANCE\n#define TEST_TOLERANCE {tolerance!r}\n#endif\n"
            + "".join(doubles) + _ints("test_status", vectors.status)
            + _ints("test_source", vectors.source))


@contextlib.contextmanager
def _terminate_like_interrupt() -> Iterator[None]:
    """While the folder is written, SIGTERM raises SystemExit(143) in the main thread, so the
    staging folder is removed as on Ctrl-C (KeyboardInterrupt); the previous handler is put
    back after. Elsewhere than the main thread no handler can be set, and none is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:  # None: a handler set outside Python, which Python cannot put back
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _staging_folder(parent: Path) -> Path:
    """A new folder ``.rlmpc-XXXXXXXX`` in ``parent`` (short: any --out name that fits the file
    system has a staging name that fits too), made with the umask's ordinary modes."""
    for _ in range(100):
        staging = parent / f".rlmpc-{secrets.token_hex(4)}"
        try:
            staging.mkdir()
        except FileExistsError:
            continue
        return staging
    raise ParameterError(f"cannot make a staging folder in {parent}: 100 random names taken")


def _warn(message: str) -> None:
    warnings.warn(message, stacklevel=3)


def controller_kind(controller: LMPC | RobustLMPC, design: ControllerDesign) -> str:
    """The exported controller's name: a pulse basis (pole 0, one input value a horizon step)
    is standard MPC (tube MPC with a tube), else Laguerre MPC."""
    if design.funnel:
        return "certified funnel law (no QP)"
    standard = controller.basis.pole == 0.0 and all(
        order == controller.basis.horizon for order in controller.basis.orders)
    if controller.robust:
        return "tube MPC (pulse basis)" if standard else "robust tube LMPC"
    return "standard MPC (pulse basis)" if standard else "LMPC"


def export_controller(controller: LMPC | RobustLMPC, out_dir: str | os.PathLike[str], *,
                      precision: Precision = "double", prefix: str = "rlmpc_",
                      scenario: str = "(Python API)", test_steps: int = 160,
                      e0: np.ndarray | None = None, off_model: bool = True,
                      max_flash: int = limits.DEFAULT_EXPORT_FLASH,
                      on_warning: Callable[[str], None] | None = None,
                      streaming: bool = False) -> dict[str, Any]:
    """Write ``controller`` (built with ``native=False``; its arrays are read) as C99
    into ``out_dir``, a folder that must not exist (module docstring). ``streaming`` (a
    trajectory's controller): store no reference, the caller passes the reference preview to
    each step (``<prefix>controller_step_preview``), so a path of any length runs in fixed
    memory; the test vectors carry the samples their previews are taken from. ``off_model`` puts
    five steps of eight times D into the test vectors' closed loop (so they exercise the
    re-anchoring and the fallbacks); without it the loop stays on the model (for timing).
    ``max_flash`` (bytes) bounds the estimated flash; constant tables past
    :data:`~rlmpc.limits.LARGE_EXPORT_BYTES` are reported through ``on_warning`` (default: a
    Python warning) before they are written. Returns a summary."""
    out = check_arguments(out_dir, precision, prefix, max_flash)
    if controller.native:
        raise ParameterError("export a controller built with native=False: the test vectors "
                             "are its Python step, the reference the C code is checked against")
    if (not isinstance(test_steps, int) or isinstance(test_steps, bool)
            or not 1 <= test_steps <= limits.MAX_STEPS):
        raise ParameterError(f"test_steps must be a whole number in [1, {limits.MAX_STEPS:,}], "
                             f"got {str(test_steps)[:40]}")
    try:
        design = dataclasses.replace(controller.design, guard_tolerance=GUARD_TOLERANCE)
    except ValueError as error:  # what the C step's layout cannot hold
        raise ParameterError(f"the C step cannot carry this controller: {error}") from None
    kind = controller_kind(controller, design)
    if not isinstance(streaming, bool):
        raise ParameterError(f"streaming must be True or False, got {str(streaming)[:40]}")
    if streaming and not design.time_varying:
        raise ParameterError("--streaming passes a trajectory's reference to each step; this "
                             "scenario's reference is a circle (a constant model): export it "
                             "without --streaming")
    stored = design  # the reference the test vectors' previews are taken from
    size, condition = check_design(design, precision, max_flash, f"the {kind}", streaming)
    if streaming:
        design = streaming_design(design)
    if precision == "float":  # the tolerances scaled to float (rlmpc.export.checks)
        design = scaled_tolerances(design, FLOAT_PRIMAL_TOLERANCE,
                                   guard_tolerance("float", design))
    wheel = max(abs(design.wheel_lower), abs(design.wheel_upper))
    tolerance = test_tolerance(precision, condition, wheel)
    why = (f"eps ({precision}) x kappa(H) {condition:.4g} x max|w| {wheel:g} rad/s, the "
           "first-order error of a QP solution whose data are rounded to relative size eps")
    if size.constant_bytes > limits.LARGE_EXPORT_BYTES:
        (on_warning or _warn)(
            f"the constant tables take about {limits.format_bytes(size.constant_bytes)} of "
            f"flash ({size.constants:,} constants in {precision}; about "
            f"{limits.format_bytes(size.flash_bytes)} with the code, --max-flash "
            f"{max_flash:,} B)" + (f": {design.windows:,} samples of the reference, 4 "
                                  "numbers each" if design.reference is not None
                                  and design.time_varying else ""))
    start = np.array([-0.10, -0.20, -0.20]) if e0 is None else np.asarray(e0, dtype=np.float64)
    steps = min(test_steps, design.windows) if design.time_varying else test_steps
    vectors = closed_loop_vectors(controller, start, steps, off_model=off_model)
    reals, ints = _storage_sizes(design)
    step_dir, daqp_dir = native_sources()
    out.parent.mkdir(parents=True, exist_ok=True)
    with _terminate_like_interrupt():
        staging = _staging_folder(out.parent)
        try:
            preview = None if not streaming else np.asarray(stored.reference).reshape(
                -1, REFERENCE_WIDTH)[:steps + design.planner.qp.source.horizon - 1]  # type: ignore[union-attr]
            _write_folder(staging, step_dir, daqp_dir, controller, design, vectors, reals, ints,
                          preview,
                          kind=kind, precision=precision, prefix=prefix, scenario=scenario,
                          tolerance=tolerance, why=why, size=size)
            if os.path.lexists(out):  # made by someone else while this one was written
                raise ParameterError(f"--out {out} appeared while the export was written; "
                                     "nothing was replaced")
            staging.rename(out)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
    return {"out": str(out), "controller": kind, "precision": precision, "prefix": prefix,
            "test_steps": int(steps), "windows": design.windows,
            "variables": design.planner.qp.size, "rows": design.planner.qp.rows,
            "condition": condition, "test_tolerance": tolerance,
            "guard_tolerance": design.guard_tolerance,
            "constant_bytes": size.constant_bytes, "flash_estimate": size.flash_bytes,
            "streaming": bool(design.streaming)}


def _write_folder(staging: Path, step_dir: Path, daqp_dir: Path,
                  controller: LMPC | RobustLMPC, design: ControllerDesign, vectors: TestVectors,
                  reals: str, ints: str, preview: np.ndarray | None, *, kind: str, precision: Precision, prefix: str, scenario: str,
                  tolerance: float, why: str, size: ExportSize) -> None:
    for sub in ("include", "src", "test", "daqp"):
        (staging / sub).mkdir()
    for name in CONTROLLER_HEADERS:
        shutil.copy(step_dir / name, staging / "include" / name)
    for name in CONTROLLER_SOURCES:
        shutil.copy(step_dir / name, staging / "src" / name)
    shutil.copytree(daqp_dir / "src", staging / "daqp" / "src")
    shutil.copytree(daqp_dir / "include", staging / "daqp" / "include")
    shutil.copy(daqp_dir / "LICENSE", staging / "daqp" / "LICENSE")
    ts = float(controller.problem.model.ts)
    (staging / "include" / f"{prefix}controller.h").write_text(
        _controller_header(prefix, design, reals, ints, ts, kind, precision))
    with open(staging / "src" / f"{prefix}controller.c", "w", encoding="ascii") as source:
        _write_controller_source(source, prefix, design)
    (staging / "test" / "test_vectors.h").write_text(
        _vectors_header(vectors, design.outputs, tolerance, why, preview))
    (staging / "test" / "test_controller.c").write_text(
        templates.TEST_PROGRAM.replace("PREFIX", prefix))
    precision_flags = "-DDAQP_SINGLE_PRECISION" if precision == "float" else ""
    (staging / "Makefile").write_text(templates.MAKEFILE.format(
        prefix=prefix, strict=STRICT_CFLAGS, daqp=DAQP_CFLAGS, precision_flags=precision_flags))
    (staging / "CMakeLists.txt").write_text(templates.CMAKE.format(
        prefix=prefix, precision=precision, daqp=DAQP_CFLAGS,
        float_definitions=("add_compile_definitions(DAQP_SINGLE_PRECISION)"
                           if precision == "float" else "")))
    (staging / "README.md").write_text(templates.README.format(
        prefix=prefix, kind=kind, scenario=scenario, precision=precision,
        daqp_version=(daqp_dir / "VERSION").read_text().strip(), strict=STRICT_CFLAGS,
        steps=vectors.errors.shape[0], cross=templates.CROSS_FLAGS,
        tolerance_text=f"{tolerance:.3g} rad/s = {why}.",
        constant_bytes=limits.format_bytes(size.constant_bytes),
        flash=limits.format_bytes(size.flash_bytes),
        streaming_text="" if not design.streaming or design.planner.qp.source is None
        else templates.STREAMING_README.format(
            prefix=prefix, upper=prefix.upper(), preview=design.planner.qp.source.horizon)))
