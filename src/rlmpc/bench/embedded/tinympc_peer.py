"""TinyMPC on the paper's model: from Python, and its generated code in a C loop.

TinyMPC solves the standard MPC of the same model, horizon and limits (it has no tube and
no Laguerre basis): Np = 15 inputs over N = 16 knot points, Q and R of the paper, the box
E on every knot point and the feedback box U(k) of the circle on every input. Its settings
are its defaults (rho = :data:`RHO`, tolerances 1e-3, at most 1000 iterations): TinyMPC as a
user sets it up. Its terminal weight follows from rho (the Riccati solution for Q + rho I,
R + rho I), not the DARE's P of our standard MPC, so its first input is compared with
ours (recorded in ``bench.json``) but not required to agree.

The generated code (``tiny_data.cpp`` and TinyMPC's sources with Eigen, from the tinympc
package) prints a line on every solve through ``std::cout``. The timing program is built
twice on the host, as generated (its output sent to /dev/null) and with that one statement
removed from the build's copy; on the board only without it (semihosting output would be
timed otherwise). The float build changes ``typedef double tinytype`` in the copy.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ...model.plant import draw_disturbances
from ...model.problem import TrackingProblem
from .builds import Outcome, run_board_program, run_host_program
from .environments import run_job
from .peer_output import PeerOutputError, field, flags, numbers, texts
from .programs import HARNESS_H, TINYMPC_LOOP
from .replay import Replay

__all__ = ["KNOTS", "RHO", "generate_and_time", "run_generated"]

RHO = 1.0  # TinyMPC's default ADMM penalty
KNOTS = 16  # x_0..x_15 and u_0..u_14: the paper's Np = 15
_PRINT = re.compile(r'std::cout << "Solver converged in " << solver->work->iter '
                    r'<< " iterations" << std::endl;')


def _job(problem: TrackingProblem, replay: Replay, repeats: int, code_dir: Path,
         seed: int) -> dict[str, Any]:
    a, b = problem.model.matrices
    lower, upper = problem.feedback_bounds
    steps = replay.steps
    disturbances = draw_disturbances(problem.disturbance, steps, seed)
    return {"a": a.tolist(), "b": b.tolist(), "q": problem.q.tolist(), "r": problem.r.tolist(),
            "x_min": (-problem.error_limit).tolist(), "x_max": problem.error_limit.tolist(),
            "u_min": lower.tolist(), "u_max": upper.tolist(), "knots": KNOTS, "rho": RHO,
            "replay": replay.errors.tolist(), "repeats": repeats,
            "closed_loop": {"e0": replay.e0.tolist(),
                            "disturbances": np.asarray(disturbances).tolist()},
            "codegen_dir": str(code_dir)}


def generate_and_time(python: Path, problem: TrackingProblem, replay: Replay, repeats: int,
                      folder: Path, seed: int) -> dict[str, Any]:
    """Run the job in TinyMPC's environment: the Python timing on the replay, the closed
    loop of the paper run (linear plant, d uniform in D, ``seed``) and the code in
    ``folder / "code"``. The result has ``status``; an ``"ok"`` one, checked field by field
    (:mod:`.peer_output`; a result of another shape is a failed status), has ``versions``,
    ``replay`` (``median_s``, ``max_abs_difference_from_our_mpc``, ``mean_iterations``,
    ``unsolved``), ``closed_loop`` (``errors``, ``inputs``, ``solved``) and ``codegen``
    (``dir``: ``folder / "code"``)."""
    code_dir = folder / "code"
    result = run_job(python, "tinympc", _job(problem, replay, repeats, code_dir, seed))
    if result["status"] != "ok":
        return result
    try:
        return _checked(result, replay, code_dir)
    except PeerOutputError as e:
        return {"status": f"failed: the TinyMPC job's result is not what it writes: {e}"}


def _checked(result: dict[str, Any], replay: Replay, code_dir: Path) -> dict[str, Any]:
    """The figures of an "ok" result, each of the shape the job script writes."""
    steps = replay.steps
    first = numbers(result, "replay.first_inputs", (steps, 2))
    fastest = numbers(result, "replay.fastest_s", (steps,), finite=True)
    iterations = numbers(result, "replay.iterations", (steps,), finite=True)
    solved = flags(result, "replay.solved", steps)
    status = field(result, "codegen.status")
    if status != 0 or isinstance(status, bool):
        raise PeerOutputError(f"TinyMPC's code generation returned status {status!r}, not 0")
    if not code_dir.is_dir():
        raise PeerOutputError(f"TinyMPC's code generation left no folder {code_dir}")
    return {
        "status": "ok", "versions": texts(result, "versions"),
        "replay": {"median_s": float(np.median(fastest)),
                   "max_abs_difference_from_our_mpc": float(np.max(np.abs(
                       first - replay.mpc_feedback))),
                   "mean_iterations": float(np.mean(iterations)),
                   "unsolved": int(steps - sum(solved))},
        "closed_loop": {"errors": numbers(result, "closed_loop.errors", (steps + 1, 3)).tolist(),
                        "inputs": numbers(result, "closed_loop.inputs", (steps, 2)).tolist(),
                        "solved": flags(result, "closed_loop.solved", steps)},
        "codegen": {"dir": str(code_dir)}}


def _prepare(code: Path, folder: Path, replay: Replay, *, precision: str, quiet: bool) -> Path:
    copy = folder / "code"
    shutil.copytree(code, copy)
    if quiet:  # the per-solve print, removed from this copy only
        admm = copy / "tinympc" / "admm.cpp"
        text, count = _PRINT.subn("", admm.read_text())
        if count != 1:
            raise ValueError(f"{admm}: the per-solve print was found {count} times, not once")
        admm.write_text(text)
    if precision == "float":
        for types in (copy / "tinympc" / "types.hpp", copy / "include" / "tinympc" / "types.hpp"):
            text = types.read_text()
            if "typedef double tinytype;" not in text:
                raise ValueError(f"{types} does not declare 'typedef double tinytype;'")
            types.write_text(text.replace("typedef double tinytype;", "typedef float tinytype;"))
    (folder / "replay.h").write_text(replay.header(replay.mpc_feedback))
    (folder / "harness.h").write_text(HARNESS_H)
    (folder / "tinympc_loop.cpp").write_text(TINYMPC_LOOP)
    return copy


def run_generated(code: Path, replay: Replay, folder: Path, *, board: bool, precision: str,
                  repeat: int, quiet: bool = True) -> Outcome:
    """Build TinyMPC's generated code (a copy, in ``folder``) with the loop and run it."""
    copy = _prepare(code, folder, replay, precision=precision, quiet=quiet)
    sources = [copy / "src" / "tiny_data.cpp", *sorted((copy / "tinympc").glob("*.cpp")),
               folder / "tinympc_loop.cpp"]
    # the generated code's own example main and the unused generator sources are left out
    sources = [s for s in sources if s.name not in ("tiny_main.cpp", "codegen.cpp")]
    includes = [copy / "include", copy / "include" / "Eigen", copy, folder]
    if board:
        return run_board_program([], sources, includes, {"REPEAT": 1}, folder / "board",
                                 replay.steps)
    return run_host_program([], sources, includes, {"REPEAT": repeat}, folder / "host")
