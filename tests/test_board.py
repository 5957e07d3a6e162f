"""Board harness: C programs built for the emulated Cortex-M4F (QEMU mps2-an386) and run there.

The tests that build or run programs need arm-none-eabi-gcc with newlib and qemu-system-arm;
without them they are skipped, naming the missing tools (CI installs them with apt-get).

Floating point on the board against Python, the tolerance each test allows:

* double precision (software on this FPU: libgcc's routines, newlib's libm): the recurrence
  (+, *) and sqrt are bit for bit equal to Python's floats; exp within 1 ulp of math.exp.
* single precision (the FPU): the harness compiles with -ffp-contract=off, so every operation
  rounds once, like NumPy's float32: the recurrence and sqrtf are bit for bit equal to the
  same operations on np.float32; expf within 1 ulp of exp rounded to float32.
"""

from __future__ import annotations

import math
import struct
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rlmpc.errors import BoardTimeoutError, ToolchainError
from rlmpc.export import board
from rlmpc.export.board import (
    build_for_board,
    double_to_hex,
    float_to_hex,
    hex_to_double,
    hex_to_float,
    run_on_board,
    section_sizes,
)

_MISSING = board.missing_tools()
needs_board = pytest.mark.skipif(
    bool(_MISSING),
    reason=f"board harness needs {', '.join(_MISSING)} (apt-get install gcc-arm-none-eabi "
    "libnewlib-arm-none-eabi qemu-system-arm)",
)

STEPS = 12
# The recurrence x+ = A x + b: contracting (|A| < 1), entries with long binary expansions.
A = [[0.3 * math.sin(1.0 + i + 2.0 * j) for j in range(3)] for i in range(3)]
B = [math.sqrt(2.0) / (i + 3) for i in range(3)]
X0 = [math.pi / 10, math.e / 10, -1.0 / 3.0]

PROGRAM = r"""
#include <math.h>
#include <stdint.h>
#include "board_io.h"

#ifdef USE_FLOAT
typedef float real;
#define SQRT sqrtf
#define EXP expf
#define WRITE_HEX board_write_hex_float
#else
typedef double real;
#define SQRT sqrt
#define EXP exp
#define WRITE_HEX board_write_hex_double
#endif

/* Not const and externally visible: GCC must not fold the computation at compile time. */
real A[3][3] = CONST_A;
real b[3] = CONST_B;
real x[3] = CONST_X0;
real xs[STEPS][3], norms[STEPS], exps[STEPS];

int main(void)
{
    board_cycles_start();
    uint64_t t0 = board_cycles();
    for (int k = 0; k < STEPS; ++k) {
        real y[3];
        for (int i = 0; i < 3; ++i) {
            real acc = b[i];
            for (int j = 0; j < 3; ++j) {
                acc = acc + A[i][j] * x[j];
            }
            y[i] = acc;
        }
        for (int i = 0; i < 3; ++i) {
            x[i] = y[i];
            xs[k][i] = y[i];
        }
        norms[k] = SQRT(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
        exps[k] = EXP(x[0] - x[2]);
    }
    uint64_t t1 = board_cycles();
    for (int k = 0; k < STEPS; ++k) {
        board_write("x ");
        for (int i = 0; i < 3; ++i) {
            WRITE_HEX(xs[k][i]);
            board_write(" ");
        }
        board_write("norm ");
        WRITE_HEX(norms[k]);
        board_write(" exp ");
        WRITE_HEX(exps[k]);
        board_write("\n");
    }
    board_write("ticks ");
    board_write_int((long)(t1 - t0));
    board_write("\n");
    return 0;
}
"""


def _c_array(values, single: bool) -> str:
    """A C initialiser whose literals are exactly ``values`` (as doubles or float32s)."""
    if isinstance(values[0], list):
        return "{" + ", ".join(_c_array(row, single) for row in values) + "}"
    if single:
        return "{" + ", ".join(float(np.float32(v)).hex() + "f" for v in values) + "}"
    return "{" + ", ".join(v.hex() for v in values) + "}"


def _build_recurrence(tmp_path: Path, single: bool) -> Path:
    src = tmp_path / "recurrence.c"
    src.write_text(PROGRAM)
    defines = {
        "STEPS": STEPS,
        "CONST_A": _c_array(A, single),
        "CONST_B": _c_array(B, single),
        "CONST_X0": _c_array(X0, single),
    }
    if single:
        defines["USE_FLOAT"] = None
    return build_for_board([src], out_dir=tmp_path, defines=defines,
                           extra_cflags=["-Wall", "-Wextra", "-Werror"],
                           name="float" if single else "double")


def _parse(stdout: str, parse):
    """(rows of [x0, x1, x2, norm, exp], ticks) from the recurrence program's output."""
    rows, ticks = [], None
    for line in stdout.splitlines():
        words = line.split()
        if words[0] == "x":
            rows.append([parse(w) for w in (*words[1:4], words[5], words[7])])
        elif words[0] == "ticks":
            ticks = int(words[1])
    return rows, ticks


def _ordered(bits: int, width: int) -> int:
    """A float's bit pattern mapped to an integer that counts ulps across zero."""
    sign = 1 << (width - 1)
    return bits if bits < sign else sign - bits


def _ulps_double(a: float, b: float) -> int:
    ia, ib = (struct.unpack(">Q", struct.pack(">d", v))[0] for v in (a, b))
    return abs(_ordered(ia, 64) - _ordered(ib, 64))


def _ulps_float(a: float, b: float) -> int:
    ia, ib = (struct.unpack(">I", struct.pack(">f", v))[0] for v in (a, b))
    return abs(_ordered(ia, 32) - _ordered(ib, 32))


def _reference(real):
    """The recurrence computed on the host, operation by operation in the type ``real``."""
    a = [[real(v) for v in row] for row in A]
    b = [real(v) for v in B]
    x = [real(v) for v in X0]
    rows = []
    for _ in range(STEPS):
        y = []
        for i in range(3):
            acc = b[i]
            for j in range(3):
                acc = acc + a[i][j] * x[j]
            y.append(acc)
        x = y
        sq = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
        rows.append([*x, real(math.sqrt(sq)) if real is float else np.sqrt(sq),
                     real(math.exp(float(x[0] - x[2])))])
    return rows


# ---- host-side helpers (no toolchain needed) ----


def test_hex_round_trip_is_exact():
    for v in (0.1, -math.pi, 5e-324, float("inf"), -0.0, 1.0 + 2.0**-52):
        assert double_to_hex(v) == struct.pack(">d", v).hex()
        assert struct.pack(">d", hex_to_double(double_to_hex(v))) == struct.pack(">d", v)
    assert hex_to_double("3ff6a09e667f3bcd") == math.sqrt(2.0)
    assert hex_to_float("3fb504f3") == float(np.float32(math.sqrt(2.0)))
    assert float_to_hex(float(np.float32(0.1))) == "3dcccccd"
    with pytest.raises(ValueError, match="16 hex digits"):
        hex_to_double("3ff")


def test_missing_tools_are_named():
    assert board.find_toolchain(path="/nonexistent") is None
    assert board.missing_tools(path="/nonexistent") == [
        "arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm"]
    with pytest.raises(ToolchainError, match="missing arm-none-eabi-gcc.*apt-get install"):
        board.require_toolchain(path="/nonexistent")


def test_harness_files_are_in_the_package():
    for name in ("board_io.h", "board_io.c", "startup.c", "board.ld"):
        assert (board.BOARD_DIR / name).is_file(), name
    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert '"export/board/*"' in pyproject


# ---- on the board ----


@needs_board
def test_double_matches_python_bit_for_bit(tmp_path):
    run = run_on_board(_build_recurrence(tmp_path, single=False))
    assert run.ok, run.stdout + run.emulator_output
    rows, ticks = _parse(run.stdout, hex_to_double)
    ref = _reference(float)
    assert len(rows) == STEPS
    for k, (got, want) in enumerate(zip(rows, ref, strict=True)):
        # x (+ and *) and sqrt: IEEE-754 correctly rounded on both sides
        assert [double_to_hex(v) for v in got[:4]] == [double_to_hex(v) for v in want[:4]], k
        assert _ulps_double(got[4], want[4]) <= 1, (k, got[4], want[4])  # newlib's exp
    assert ticks is not None and ticks > 0


@needs_board
def test_float_matches_numpy_float32(tmp_path):
    run = run_on_board(_build_recurrence(tmp_path, single=True))
    assert run.ok, run.stdout + run.emulator_output
    rows, _ = _parse(run.stdout, hex_to_float)
    ref = _reference(np.float32)
    assert len(rows) == STEPS
    for k, (got, want) in enumerate(zip(rows, ref, strict=True)):
        assert [float_to_hex(v) for v in got[:4]] == [float_to_hex(float(v)) for v in want[:4]], k
        assert _ulps_float(got[4], float(want[4])) <= 1, (k, got[4], want[4])  # newlib's expf
    # and float32 tracks the double computation to float32 precision
    for got, want in zip(rows, _reference(float), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5)


@needs_board
def test_instruction_count_is_exact_and_deterministic(tmp_path):
    src = tmp_path / "count.c"
    src.write_text(textwrap.dedent("""
        #include <stdint.h>
        #include "board_io.h"
        int main(void)
        {
            uint32_t n = 1000000;
            board_cycles_start();
            uint64_t t0 = board_cycles();
            __asm volatile("1: subs %0, %0, #1\\n\\tbne 1b" : "+r"(n) : : "cc");
            uint64_t t1 = board_cycles();
            board_write_int((long)(t1 - t0));
            board_write("\\n");
            return 0;
        }
    """))
    elf = build_for_board([src], out_dir=tmp_path)
    first, second = run_on_board(elf), run_on_board(elf)
    assert first.ok and second.ok
    assert first.stdout == second.stdout  # -icount: the same count every run
    instructions = first.instructions(int(first.stdout))
    # 2 instructions per iteration, plus the few of board_cycles() around them
    assert 2_000_000 <= instructions <= 2_000_000 + 40, instructions
    # shift 10: 25.6 ticks per instruction, so the loop spans 51 million ticks, three wraps of
    # the 24-bit SysTick (each adds its handler's instructions); shift 0: a tick is 40
    for shift in (0, 10):
        run = run_on_board(elf, icount_shift=shift)
        assert abs(run.instructions(int(run.stdout)) - 2_000_000) <= 100, shift
    host_time = run_on_board(elf, icount_shift=None)
    with pytest.raises(ValueError, match="no -icount"):
        host_time.instructions(int(host_time.stdout))


@needs_board
def test_exit_code_is_reported(tmp_path):
    src = tmp_path / "exit3.c"
    src.write_text('#include "board_io.h"\nint main(void) { board_write("bye\\n"); '
                   "board_exit(3); }\n")
    run = run_on_board(build_for_board([src], out_dir=tmp_path))
    assert run.returncode == 3 and not run.ok
    assert run.stdout == "bye\n"
    src.write_text("int main(void) { return 0; }\n")
    assert run_on_board(build_for_board([src], out_dir=tmp_path)).ok


@needs_board
def test_fault_exits_at_once_with_its_name(tmp_path):
    src = tmp_path / "fault.c"
    src.write_text('int main(void) { __asm volatile("udf #0"); return 0; }\n')
    run = run_on_board(build_for_board([src], out_dir=tmp_path), timeout=10.0)
    assert run.returncode == 125
    assert "HardFault" in run.stdout


@needs_board
def test_endless_program_is_killed_at_the_timeout(tmp_path):
    src = tmp_path / "forever.c"
    src.write_text('#include "board_io.h"\nvolatile unsigned n;\n'
                   'int main(void) { board_write("spinning\\n"); for (;;) { n++; } }\n')
    elf = build_for_board([src], out_dir=tmp_path)
    with pytest.raises(BoardTimeoutError, match=r"did not exit within 1 s(.|\n)*spinning"):
        run_on_board(elf, timeout=1.0)


@needs_board
def test_build_failure_raises_with_the_compiler_message(tmp_path):
    src = tmp_path / "broken.c"
    src.write_text("int main(void) { return undeclared_name; }\n")
    with pytest.raises(ToolchainError, match="undeclared_name"):
        build_for_board([src], out_dir=tmp_path)
    assert not (tmp_path / "prog.elf").exists()
    with pytest.raises(ToolchainError, match="does not exist"):
        build_for_board([tmp_path / "absent.c"], out_dir=tmp_path)


@needs_board
def test_section_sizes(tmp_path):
    elf = _build_recurrence(tmp_path, single=False)
    sizes = section_sizes(elf)
    assert sizes["text"] > 0 and sizes["data"] >= 0 and sizes["bss"] > 0
    assert sizes["flash"] == sizes["text"] + sizes["data"]
    assert sizes["ram"] == sizes["data"] + sizes["bss"]
    # the program's arrays (doubles: 9 + 3 + 3 + 12 * 5) are in RAM, the 32 KB heap is not
    assert 75 * 8 <= sizes["ram"] < 32 * 1024
