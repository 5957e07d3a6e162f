"""``rlmpc export``: the generated C controller against rlmpc's Python controller.

On the host the export is built with its own Makefile (``-std=c99 -Wall -Wextra -Werror
-pedantic``), replays its test vectors, and is loaded through ctypes to follow a closed loop
it has never seen (a nonlinear robot in a slip patch) step by step with the Python
controller. On the emulated Cortex-M4F (QEMU mps2-an386) the same test program runs in
double and in float. Tolerances: 1e-12 rad/s in double; in float FLOAT_BOUND (the measured
worst difference is about 6e-6 rad/s on the paper run), and `make check` passes out of the
box in both (its own tolerance, by precision, is written into the test vectors).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from rlmpc import NonlinearPlant, limits, paper_problem
from rlmpc.bench.runner import figure_eight_problem
from rlmpc.control.controller import LMPC
from rlmpc.control.robust import RobustLMPC
from rlmpc.errors import ParameterError
from rlmpc.export import board
from rlmpc.export.codegen import CONTROLLER_SOURCES, export_controller

PAPER = paper_problem()
E0 = np.array([-0.10, -0.20, -0.20])
DOUBLE_BOUND = 1e-12  # rad/s
BOARD_DOUBLE_BOUND = 1e-9  # rad/s: the board's double arithmetic and libm against the host's
FLOAT_BOUND = 1e-3  # rad/s: float's epsilon times the wheel speeds, amplified by the QP
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="the host tests of the export need cc and make")


class StepResult(ctypes.Structure):
    _fields_ = [("outputs", ctypes.c_double * 16), ("status", ctypes.c_int),
                ("source", ctypes.c_int), ("iterations", ctypes.c_int),
                ("solve_time", ctypes.c_double), ("saturated", ctypes.c_int),
                ("recovered", ctypes.c_int)]


def _export(tmp_path: Path, controller, name: str, **options) -> Path:  # type: ignore[no-untyped-def]
    out = tmp_path / name
    export_controller(controller, out, **options)
    return out


def _make(out: Path, *targets: str, extra: str = "") -> subprocess.CompletedProcess[str]:
    command = ["make", "-s", "-C", str(out), *targets]
    if extra:
        command.append(f"EXTRA_CFLAGS={extra}")
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


def _worst(stdout: str, hexadecimal: bool) -> tuple[float, int, int]:
    found = re.search(r"worst (\S+) status_differs (\d+) source_differs (\d+)", stdout)
    assert found, stdout
    value = found.group(1)
    worst = board.hex_to_double(value) if hexadecimal else float(value)
    return worst, int(found.group(2)), int(found.group(3))


@needs_cc
@pytest.mark.parametrize("robust", [True, False], ids=["robust_lmpc", "lmpc"])
def test_the_export_replays_its_vectors_in_double_and_float(tmp_path, robust) -> None:  # type: ignore[no-untyped-def]
    build = RobustLMPC if robust else LMPC
    double = _export(tmp_path, build(PAPER, native=False), "double")
    run = _make(double, "check")
    assert run.returncode == 0, run.stdout + run.stderr
    worst, status, source = _worst(run.stdout, False)
    assert worst <= DOUBLE_BOUND and status == 0 and source == 0
    single = _export(tmp_path, build(PAPER, native=False), "float", precision="float")
    run = _make(single, "check")  # out of the box: the tolerance is the float export's own
    assert run.returncode == 0, run.stdout + run.stderr
    worst, status, source = _worst(run.stdout, False)
    assert worst <= FLOAT_BOUND


@needs_cc
@pytest.mark.parametrize("robust", [True, False], ids=["robust_lmpc", "lmpc"])
def test_a_trajectory_exports_with_its_windows_condensed_at_the_step(tmp_path, robust) -> None:  # type: ignore[no-untyped-def]
    """The figure-eight: 300 samples of the reference (v_r, omega_r, w_ff: 32 bytes a
    sample), each window condensed by the exported step from them, as the native step does."""
    eight = figure_eight_problem()
    build = RobustLMPC if robust else LMPC
    out = tmp_path / "eight"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = export_controller(build(eight, native=False), out, test_steps=300)
    # constant tables past LARGE_EXPORT_BYTES are reported with their size; per sample only
    # the reference is stored, so neither controller's tables are large here
    large = summary["constant_bytes"] > limits.LARGE_EXPORT_BYTES
    assert not large
    messages = [str(w.message) for w in caught if "constant tables" in str(w.message)]
    assert len(messages) == int(large)
    run = _make(out, "check")
    assert run.returncode == 0, run.stdout + run.stderr
    worst, status, source = _worst(run.stdout, False)
    assert worst <= DOUBLE_BOUND and status == 0 and source == 0
    assert "#define RLMPC_CONTROLLER_SAMPLES 300" in (out / "include" / "rlmpc_controller.h").read_text()


@needs_cc
def test_the_shared_library_follows_the_python_controller_off_the_model(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = _export(tmp_path, RobustLMPC(PAPER, native=False), "lib", prefix="bot_")
    run = _make(out, "shared")
    assert run.returncode == 0, run.stderr
    library = ctypes.CDLL(str(out / "build" / "libbot_controller.so"))
    library.bot_controller_workspace_size.restype = ctypes.c_size_t
    workspace = ctypes.create_string_buffer(library.bot_controller_workspace_size())
    assert library.bot_controller_init(workspace) == 0
    reference = RobustLMPC(PAPER, native=False)
    slips = np.full((120, 2), 0.15)
    slips[30:45] = 0.5  # off the model: the tube is left, the QP fails, the guard clips
    plant = NonlinearPlant(PAPER.model, slips)
    e = plant.reset(E0)
    reference.reset(e)
    vector = ctypes.c_double * 3
    assert library.bot_controller_reset(workspace, vector(*e), None, 0) == 0
    result, recovered = StepResult(), 0
    for k in range(120):
        expected = reference.step(e)
        assert library.bot_controller_step(workspace, vector(*e), ctypes.byref(result)) == 0
        np.testing.assert_allclose(result.outputs[:2], expected.wheel_speeds, rtol=0,
                                   atol=DOUBLE_BOUND)
        assert (result.status, result.source, result.recovered) == (
            int(expected.status), int(expected.source), int(expected.recovered))
        recovered += result.recovered
        e = plant.step(k, expected.wheel_speeds)
    assert recovered > 0
    # a measurement that is not finite is refused and the state kept
    assert library.bot_controller_step(workspace, vector(float("nan"), 0.0, 0.0),
                                       ctypes.byref(result)) == -5
    # the C API's other refusals: a step before any reset, a reset that is not finite or
    # starts before the reference
    fresh = ctypes.create_string_buffer(library.bot_controller_workspace_size())
    assert library.bot_controller_init(fresh) == 0
    assert library.bot_controller_step(fresh, vector(*E0), ctypes.byref(result)) == -4
    assert library.bot_controller_reset(fresh, vector(float("inf"), 0.0, 0.0), None, 0) == -5
    assert library.bot_controller_reset(fresh, vector(*E0), None, -1) == -2
    assert library.bot_controller_reset(fresh, vector(*E0), vector(float("nan"), 0.0), 0) == -5


@needs_cc
def test_the_controller_allocates_and_prints_nothing_and_two_prefixes_link(tmp_path) -> None:  # type: ignore[no-untyped-def]
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("needs nm (binutils)")
    outs = [_export(tmp_path, RobustLMPC(PAPER, native=False), "a", prefix="left_"),
            _export(tmp_path, LMPC(PAPER, native=False), "b", prefix="right_")]
    for out in outs:
        assert _make(out, "all").returncode == 0
        for obj in ("core_rlmpc.o", "core_window.o", "core_window_ldp.o", "core_sample_model.o",
                    "core_funnel.o", f"core_{out.name == 'a' and 'left_' or 'right_'}controller.o"):
            undefined = subprocess.run([nm, "-u", str(out / "build" / obj)],
                                       capture_output=True, text=True, check=True).stdout
            names = set(re.findall(r"\b(\w+)$", undefined, re.MULTILINE))
            forbidden = {"malloc", "calloc", "realloc", "free", "printf", "fprintf", "puts",
                         "fputs", "fopen", "fwrite", "putchar", "sprintf", "snprintf"}
            assert not names & forbidden, (obj, names & forbidden)
    main = tmp_path / "both.c"
    main.write_text('#include "left_controller.h"\n#include "right_controller.h"\n'
                    "static left_controller_workspace a; static right_controller_workspace b;\n"
                    "int main(void) { return left_controller_init(&a) || "
                    "right_controller_init(&b); }\n")
    objects = [str(outs[0] / "build" / name) for name in (
        "core_rlmpc.o", "core_window.o", "core_window_ldp.o", "core_sample_model.o",
        "core_funnel.o",
        "core_left_controller.o")]
    objects += [str(outs[1] / "build" / name) for name in (
        "core_rlmpc.o", "core_window.o", "core_window_ldp.o", "core_sample_model.o",
        "core_funnel.o",
        "core_right_controller.o")]
    objects += sorted(str(path) for path in (outs[0] / "build").glob("daqp_*.o"))
    program = tmp_path / "both"
    linked = subprocess.run(["cc", "-std=c99", f"-I{outs[0] / 'include'}",
                             f"-I{outs[1] / 'include'}", f"-I{outs[0] / 'daqp' / 'include'}",
                             str(main), *objects, "-lm", "-o", str(program)],
                            capture_output=True, text=True)
    assert linked.returncode == 0, linked.stderr
    assert subprocess.run([str(program)]).returncode == 0


def test_the_export_command_refuses_bad_arguments_in_one_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from rlmpc.cli import main

    (tmp_path / "taken").write_text("a file")
    for arguments in (["--out", str(tmp_path / "taken")],
                      ["--out", str(tmp_path / "x"), "--prefix", "9lives"],
                      ["--out", str(tmp_path / "x"), "--precision", "half"],
                      ["--out", str(tmp_path / "x"), "--controller", "pid"]):
        assert main(["export", *arguments]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rlmpc: "), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_bad_export_arguments_are_refused_and_leave_nothing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ParameterError, match="prefix"):
        export_controller(LMPC(PAPER, native=False), tmp_path / "x", prefix="1; rm -rf /")
    with pytest.raises(ParameterError, match="precision"):
        export_controller(LMPC(PAPER, native=False), tmp_path / "x",
                          precision="half")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="native=False"):
        export_controller(LMPC(PAPER, native=None) if LMPC(PAPER).native
                          else pytest.skip("no native step"), tmp_path / "x")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    (tmp_path / "empty").mkdir()
    for taken in ("full", "empty"):  # an existing folder is never replaced, empty or not
        with pytest.raises(ParameterError, match="exists"):
            export_controller(LMPC(PAPER, native=False), tmp_path / taken)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "full"]
    assert [p.name for p in (tmp_path / "full").iterdir()] == ["keep.txt"]


@pytest.mark.parametrize(("scenario", "precision"), [("paper", "double"), ("paper", "float"),
                                                     ("figure_eight", "float")])
def test_the_export_runs_on_an_emulated_cortex_m4f(tmp_path, scenario, precision) -> None:  # type: ignore[no-untyped-def]
    missing = board.missing_tools()
    if missing:
        pytest.skip(f"the Cortex-M4F test needs {', '.join(missing)} (apt-get install "
                    "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    problem = PAPER if scenario == "paper" else figure_eight_problem()
    steps = 160 if scenario == "paper" else 300
    out = _export(tmp_path, RobustLMPC(problem, native=False), precision, precision=precision,
                  test_steps=steps)
    # the library itself builds with the strict flags for the target
    flags = " ".join(board.TARGET_CFLAGS)
    library = subprocess.run(["make", "-s", "-C", str(out), "CC=arm-none-eabi-gcc",
                              "AR=arm-none-eabi-ar", f"EXTRA_CFLAGS={flags}",
                              "build/librlmpc_controller.a"], capture_output=True, text=True)
    assert library.returncode == 0, library.stderr
    bound = BOARD_DOUBLE_BOUND if precision == "double" else FLOAT_BOUND
    defines = {"RLMPC_BOARD": None, "RLMPC_PREFIX": "rlmpc_core_", "TEST_TOLERANCE": bound}
    if precision == "float":
        defines["DAQP_SINGLE_PRECISION"] = None
    sources = [*(out / "src" / name for name in CONTROLLER_SOURCES),
               out / "src" / "rlmpc_controller.c", out / "test" / "test_controller.c",
               *sorted((out / "daqp" / "src").glob("*.c"))]
    elf = board.build_for_board(sources, [out / "include", out / "daqp" / "include",
                                          out / "test"], tmp_path / f"board_{precision}",
                                defines, name="controller")
    run = board.run_on_board(elf, timeout=120.0)
    assert run.ok, run.stdout + run.emulator_output
    worst, status, source = _worst(run.stdout, True)
    assert worst <= bound
    if precision == "double":
        assert status == 0 and source == 0
    ticks = int(re.search(r"ticks (\d+)", run.stdout).group(1))  # type: ignore[union-attr]
    sizes = board.section_sizes(elf)
    assert run.instructions(ticks) > 0 and sizes["flash"] > 0
    print(f"\n{scenario} {precision}: worst {worst:.3g} rad/s, "
          f"{run.instructions(ticks) / steps:,.0f} "
          f"instructions per step, flash {sizes['flash']:,} B, RAM {sizes['ram']:,} B")
