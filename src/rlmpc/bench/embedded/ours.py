"""Our entries of the embedded comparison, and the floor, on the recorded loop.

* the native step (``RobustLMPC``, one C call) from Python;
* the exported controller (``rlmpc export``) in its own test program's C loop, on the host
  (its Makefile, ``-O3``) and on the board (double and float);
* DAQP's own solve time (the time it reports) on the same sequence of QPs: the floor;
* an empty program (the harness and the replay, no controller) on the board, whose flash
  and RAM are what every board program carries besides its controller and solver.

Every timing is the median over the replay's steps of each step's fastest of the repeats,
the statistic of the exported controller's test program.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...control.robust import RobustLMPC
from ...model.problem import TrackingProblem
from .builds import Outcome, run_board_program
from .programs import HARNESS_H, LoopReport
from .replay import REPLAY_STEPS, Replay

__all__ = ["BASELINE_LOOP", "daqp_floor", "empty_board_program", "exported_controller",
           "native_step_from_python"]

_EXPORT_LINE = re.compile(r"worst (\S+) status_differs (\d+) source_differs (\d+) ticks (\d+) "
                          r"median_ticks (\d+)")
FLOAT_TOLERANCE = 1e-3  # rad/s, the float export's test bound (tests/test_export.py)

BASELINE_LOOP = r"""/* No controller: the harness and the replay alone (the flash and RAM
   every board program carries besides its controller). */
#include "replay.h"
#include "harness.h"

int main(void) {
    volatile double sink = 0;
    int k;
    start_ticks();
    for (k = 0; k < REPLAY_STEPS; ++k) {
        const unsigned long long start = ticks();
        sink = sink + replay_errors[3 * k] - replay_expected[k];
        keep(0, k, ticks() - start);
    }
    report(0.0, 0, 0, 0);
    return 0;
}
"""


def _fastest_median(times: np.ndarray) -> float:
    """Median over the steps (columns) of each step's fastest repeat (rows)."""
    return float(np.median(np.min(times, axis=0)))


def native_step_from_python(problem: TrackingProblem, replay: Replay, repeats: int
                            ) -> dict[str, Any]:
    """The native step on the replay: its median and the worst difference of its u and
    u_bar from the recorded Python step's."""
    controller = RobustLMPC(problem)
    if not controller.native:
        return {"missing": "the native step is not built (no C compiler at install time)"}
    clock = time.perf_counter
    times = np.empty((repeats, replay.steps))
    worst = 0.0
    for repeat in range(repeats):
        controller.reset(replay.e0)
        for k, e in enumerate(replay.errors):
            start = clock()
            step = controller.step(e)
            times[repeat, k] = clock() - start
            if repeat == 0:
                worst = max(worst, float(np.max(np.abs(step.feedback - replay.feedback[k]))),
                            float(np.max(np.abs(step.nominal_feedback
                                                - replay.nominal_feedback[k]))))
    return {"median_step_s": _fastest_median(times), "repeats": repeats,
            "max_abs_difference_from_python_step": worst}


def daqp_floor(problem: TrackingProblem, replay: Replay, repeats: int) -> dict[str, Any]:
    """DAQP on robust LMPC's QP from each recorded e_bar, warm as in our step: the time it
    reports for its solve (``daqp_inside``) and the Python call ``update`` + ``solve``."""
    qp = RobustLMPC(problem, native=False).qp
    model = qp.new_daqp_model()
    data = [qp.data(e_bar) for e_bar in replay.nominal]
    inside = np.empty((repeats, replay.steps))
    call = np.empty((repeats, replay.steps))
    failures = 0
    clock = time.perf_counter
    for repeat in range(repeats):
        for k, (f, lower, upper) in enumerate(data):
            start = clock()
            model.update(f=f, bupper=upper, blower=lower)
            _, _, exitflag, info = model.solve()
            call[repeat, k] = clock() - start
            inside[repeat, k] = info["solve_time"]
            failures += int(repeat == 0 and exitflag != 1)
    return {"median_step_s": _fastest_median(inside), "python_call_median_s":
            _fastest_median(call), "repeats": repeats, "failures": failures}


def _export_report(stdout: str, hexadecimal: bool) -> LoopReport | None:
    found = _EXPORT_LINE.search(stdout)
    if found is None:
        return None
    text = found.group(1)
    from ...export.board import hex_to_double

    worst = hex_to_double(text) if hexadecimal else float(text)
    return LoopReport(worst, int(found.group(2)) + int(found.group(3)), -1,
                      int(found.group(4)), int(found.group(5)))


def exported_controller(problem: TrackingProblem, folder: Path, *, board: bool,
                        precision: str, repeats: int) -> Outcome:
    """``rlmpc export`` of the paper's robust LMPC (vectors on the model), built and run
    with its own test program; ``failures`` counts the steps whose status or plan source
    differ from the Python step's."""
    import shutil

    from ...export.codegen import CONTROLLER_SOURCES, export_controller

    out = folder / "export"
    export_controller(RobustLMPC(problem, native=False), out, precision=precision,  # type: ignore[arg-type]
                      off_model=False, test_steps=REPLAY_STEPS)
    if board:
        sources = [*(out / "src" / name for name in CONTROLLER_SOURCES),
                   out / "src" / "rlmpc_controller.c", out / "test" / "test_controller.c",
                   *sorted((out / "daqp" / "src").glob("*.c"))]
        defines: dict[str, object] = {
            "RLMPC_PREFIX": "rlmpc_core_",
            "TEST_TOLERANCE": 1e-9 if precision == "double" else FLOAT_TOLERANCE}
        if precision == "float":
            defines["DAQP_SINGLE_PRECISION"] = None
        return run_board_program(sources, [], [out / "include", out / "daqp" / "include",
                                               out / "test"], defines, folder / "board",
                                 REPLAY_STEPS, parse=_export_report)
    if shutil.which("cc") is None or shutil.which("make") is None:
        return Outcome(None, "needs cc and make")
    built = subprocess.run(["make", "-s", "-C", str(out), f"EXTRA_CFLAGS=-DTEST_REPEAT={repeats}",
                            "all"], capture_output=True, text=True, timeout=600, check=False)
    if built.returncode != 0:
        return Outcome(None, f"the export did not build: {built.stderr[-500:]}")
    run = subprocess.run([str(out / "build" / "test_controller")], capture_output=True,
                         text=True, timeout=600, check=False)
    report = _export_report(run.stdout, False)
    if report is None:
        return Outcome(None, f"the export's test program failed: {run.stdout[-500:]}")
    return Outcome(report)


def empty_board_program(replay: Replay, folder: Path) -> Outcome:
    """:data:`BASELINE_LOOP` on the board: the harness's and the replay's flash and RAM."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "replay.h").write_text(replay.header(replay.mpc_feedback))
    (folder / "harness.h").write_text(HARNESS_H)
    (folder / "baseline.c").write_text(BASELINE_LOOP)
    return run_board_program([folder / "baseline.c"], [], [folder], {"REPEAT": 1},
                             folder / "board", replay.steps)
