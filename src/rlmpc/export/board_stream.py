"""A path of any length streamed to an exported controller on the emulated Cortex-M4F.

:func:`stream_on_board` exports the figure-eight's robust LMPC with ``streaming`` (no
reference stored), and runs on the board (:mod:`rlmpc.export.board`) a program that, for
``steps`` steps, gives each step the preview of samples k..k+Np-1 of a path that repeats
the lap (row ``(k + j) mod L`` of the lap's reference: the lap is closed, so the repeated
path is continuous) and closes the loop on the linear error model,

    e(k+1) = A(k) e(k) + B(k) u(k) + d(k),

A(k), B(k) from the sample (``rlmpc_sample_model``, the step's own function), d(k) at a
vertex of D picked by a 32-bit linear congruential generator. The host runs the same loop
with the native step on the same path (equal to the Python step to 1e-12), and the board's
commands are compared with the host's at ``checkpoints`` steps spread over the run. The
program's RAM (``.data`` + ``.bss`` + stack and heap reserves) does not depend on
``steps``: the workspace, one preview buffer and the plant's state; the path's lap is a
``const`` table in flash. Measure with::

    python -m rlmpc.export.board_stream 100000 float
"""

from __future__ import annotations

import dataclasses
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..control.robust import RobustLMPC
from ..control.sample_model import REFERENCE_WIDTH, sample_model
from ..model.paths import figure_eight_trajectory
from ..model.problem import paper_problem
from ..model.trajectory import Trajectory
from . import board
from .checks import Precision
from .codegen import CONTROLLER_SOURCES, export_controller

__all__ = ["StreamRun", "stream_on_board"]

_LCG_A, _LCG_C = 1664525, 1013904223  # Numerical Recipes' 32-bit generator
FIGURE_EIGHT = (6.0, 60.0, 0.2)  # size (m), period (s), Ts (s): the 300-sample lap


@dataclasses.dataclass(frozen=True)
class StreamRun:
    """What :func:`stream_on_board` measured."""

    steps: int
    lap: int  # samples of the lap the path repeats
    failed_steps: int  # steps that did not return RLMPC_OK
    worst_difference: float  # rad/s, board against host at the checkpoints
    checkpoints: int
    status_differs: int  # at the checkpoints
    worst_error: tuple[float, float, float]  # max |e| over the board's run
    flash: int  # bytes of the whole program
    ram: int
    wall_time: float  # s of emulation


def _lcg_signs(state: int) -> tuple[int, np.ndarray]:
    signs = np.empty(3)
    for i in range(3):
        state = (_LCG_A * state + _LCG_C) % 2**32
        signs[i] = 1.0 if state >> 31 else -1.0
    return state, signs


def _path(lap: Trajectory, laps: int) -> Trajectory:
    """``laps`` repetitions of the closed ``lap``, sample for sample."""
    return Trajectory(lap.ts, lap.start, np.tile(lap.speeds, laps),
                      np.tile(lap.turn_rates, laps), closed=True, name="figure_eight")


def _host_run(steps: int, checkpoints: np.ndarray, e0: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, RobustLMPC]:
    """The native step along the repeated lap: the wheel speeds and statuses at the
    checkpoints."""
    paper = paper_problem()
    lap = figure_eight_trajectory(*FIGURE_EIGHT)
    horizon = 15
    laps = -(-(steps + horizon) // lap.steps)
    problem = dataclasses.replace(paper, model=dataclasses.replace(
        paper.model, reference=_path(lap, laps)))
    controller = RobustLMPC(problem, native=True)
    samples = controller.trajectory_samples
    assert samples is not None  # a trajectory
    half = problem.disturbance.halfwidths()
    centre = problem.disturbance.center
    wanted = {int(k) for k in checkpoints}
    e, state = e0.copy(), 1
    speeds, statuses = [], []
    controller.reset(e)
    for k in range(steps):
        step = controller.step(e)
        if k in wanted:
            speeds.append(step.wheel_speeds.copy())
            statuses.append(int(step.status))
        a, b = sample_model(samples.model, samples.reference[k:k + 1, 0],
                            samples.reference[k:k + 1, 1])
        state, signs = _lcg_signs(state)
        e = a[0] @ e + b[0] @ step.feedback + (centre + signs * half)
    return np.array(speeds), np.array(statuses), controller


def _program(lap_rows: np.ndarray, model: object, steps: int, checkpoints: np.ndarray,
             e0: np.ndarray, half: np.ndarray, centre: np.ndarray) -> str:
    def table(name: str, values: np.ndarray, kind: str = "c_float") -> str:
        body = ", ".join(float(v).hex() for v in np.asarray(values, dtype=np.float64).ravel())
        return f"static const {kind} {name}[{np.asarray(values).size}] = {{{body}}};\n"

    marks = ", ".join(str(int(k)) for k in checkpoints)
    return (
        '#include "rlmpc_controller.h"\n#include "sample_model.h"\n#include "board_io.h"\n\n'
        f"#define STEPS {steps}L\n#define LAP {lap_rows.shape[0]}\n"
        f"#define CHECKPOINTS {checkpoints.size}\n"
        + table("lap", lap_rows) + table("e0", e0) + table("half", half)
        + table("centre", centre) + table("input_matrix", model.input_matrix)  # type: ignore[attr-defined]
        + f"static const long marks[CHECKPOINTS] = {{{marks}}};\n"
        f"static const rlmpc_error_model plant = {{.zoh = {model.zoh}, "  # type: ignore[attr-defined]
        f".ts = {float(model.ts).hex()}, .input_matrix = input_matrix}};\n"  # type: ignore[attr-defined]
        + r"""
static rlmpc_controller_workspace ws;
static c_float preview[RLMPC_CONTROLLER_PREVIEW * RLMPC_REFERENCE_WIDTH];

int main(void) {
    rlmpc_step_result result;
    c_float e[RLMPC_STATES], next[RLMPC_STATES], a[9], b[6], worst[RLMPC_STATES] = {0};
    unsigned long state = 1;
    long k, failed = 0;
    int i, j, mark = 0;
    if (rlmpc_controller_init(&ws) != RLMPC_OK) { board_write("init failed\n"); return 2; }
    for (i = 0; i < RLMPC_STATES; ++i) e[i] = e0[i];
    if (rlmpc_controller_reset(&ws, e, NULL, 0) != RLMPC_OK) { board_write("reset\n"); return 2; }
    for (k = 0; k < STEPS; ++k) {
        const c_float *row = lap + (k % LAP) * RLMPC_REFERENCE_WIDTH;
        for (j = 0; j < RLMPC_CONTROLLER_PREVIEW; ++j)
            for (i = 0; i < RLMPC_REFERENCE_WIDTH; ++i)
                preview[j * RLMPC_REFERENCE_WIDTH + i] =
                    lap[((k + j) % LAP) * RLMPC_REFERENCE_WIDTH + i];
        if (rlmpc_controller_step_preview(&ws, e, preview, RLMPC_CONTROLLER_PREVIEW, &result)
            != RLMPC_OK) { ++failed; break; }
        if (mark < CHECKPOINTS && marks[mark] == k) {
            board_write("mark "); board_write_int(k); board_write(" ");
            board_write_hex_double((double)result.outputs[0]); board_write(" ");
            board_write_hex_double((double)result.outputs[1]); board_write(" ");
            board_write_int(result.status); board_write("\n");
            ++mark;
        }
        rlmpc_core_sample_model(&plant, row[0], row[1], a, b);
        for (i = 0; i < RLMPC_STATES; ++i) {
            c_float sign;
            state = (1664525UL * state + 1013904223UL) & 0xffffffffUL;
            sign = (state >> 31) ? 1 : -1;
            next[i] = centre[i] + sign * half[i];
            for (j = 0; j < RLMPC_STATES; ++j) next[i] += a[i * RLMPC_STATES + j] * e[j];
            for (j = 0; j < RLMPC_INPUTS; ++j)
                next[i] += b[i * RLMPC_INPUTS + j] * result.outputs[RLMPC_INPUTS + j];
        }
        for (i = 0; i < RLMPC_STATES; ++i) {
            const c_float size = next[i] < 0 ? -next[i] : next[i];
            e[i] = next[i];
            if (size > worst[i]) worst[i] = size;
        }
    }
    board_write("steps "); board_write_int(k); board_write(" failed "); board_write_int(failed);
    board_write(" worst_e");
    for (i = 0; i < RLMPC_STATES; ++i) { board_write(" "); board_write_hex_double(worst[i]); }
    board_write("\n");
    return failed != 0;
}
""")


def stream_on_board(steps: int = 100_000, precision: Precision = "float",
                    checkpoints: int = 100, folder: Path | None = None,
                    timeout: float = 3600.0) -> StreamRun:
    """Run ``steps`` streamed steps on the board and compare them with the host (module
    docstring). Raises :class:`~rlmpc.errors.ParameterError` (through
    :func:`board.require_toolchain`) where the board's tools are missing."""
    board.require_toolchain()
    root = Path(tempfile.mkdtemp(prefix="rlmpc-stream-")) if folder is None else folder
    e0 = np.array([-0.05, 0.04, -0.05])
    marks = np.unique(np.linspace(0, steps - 1, checkpoints).round().astype(int))
    host_speeds, host_status, controller = _host_run(steps, marks, e0)
    paper = paper_problem()
    lap = figure_eight_trajectory(*FIGURE_EIGHT)
    lap_problem = dataclasses.replace(paper, model=dataclasses.replace(
        paper.model, reference=_path(lap, 2)))
    out = root / "export"
    export_controller(RobustLMPC(lap_problem, native=False), out, precision=precision,
                      test_steps=20, e0=e0, streaming=True)
    samples = controller.trajectory_samples
    assert samples is not None  # a trajectory
    rows = samples.reference[:lap.steps].reshape(-1, REFERENCE_WIDTH)
    program = root / "stream.c"
    program.write_text(_program(rows, samples.model, steps, marks, e0,
                                paper.disturbance.halfwidths(), paper.disturbance.center))
    defines: dict[str, object] = {"RLMPC_BOARD": None, "RLMPC_PREFIX": "rlmpc_core_"}
    if precision == "float":
        defines["DAQP_SINGLE_PRECISION"] = None
    sources = [out / "src" / name for name in (*CONTROLLER_SOURCES, "rlmpc_controller.c")]
    sources += [program, *sorted((out / "daqp" / "src").glob("*.c"))]
    elf = board.build_for_board(sources, [out / "include", out / "daqp" / "include"],
                                root / "board", defines, name="stream")
    run = board.run_on_board(elf, timeout=timeout, icount_shift=None)
    found = re.search(r"steps (\d+) failed (\d+) worst_e (\S+) (\S+) (\S+)", run.stdout)
    if not run.ok or found is None:
        raise RuntimeError(f"the streamed run failed on the board: {run.stdout[-500:]}"
                           f"{run.emulator_output[-500:]}")
    board_marks = re.findall(r"mark (\d+) (\S+) (\S+) (-?\d+)", run.stdout)
    speeds = np.array([[board.hex_to_double(m[1]), board.hex_to_double(m[2])]
                       for m in board_marks])
    statuses = np.array([int(m[3]) for m in board_marks])
    sizes = board.section_sizes(elf)
    return StreamRun(
        steps=int(found.group(1)), lap=int(lap.steps), failed_steps=int(found.group(2)),
        worst_difference=float(np.max(np.abs(speeds - host_speeds))),
        checkpoints=int(marks.size), status_differs=int(np.sum(statuses != host_status)),
        worst_error=tuple(board.hex_to_double(found.group(i)) for i in (3, 4, 5)),  # type: ignore[arg-type]
        flash=sizes["flash"], ram=sizes["ram"], wall_time=run.wall_time)


if __name__ == "__main__":  # pragma: no cover - the measurement's command
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    chosen: Precision = "double" if len(sys.argv) > 2 and sys.argv[2] == "double" else "float"
    print(stream_on_board(count, chosen))
