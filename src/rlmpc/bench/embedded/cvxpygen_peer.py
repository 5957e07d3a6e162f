"""CVXPYgen's generated C for robust LMPC's nominal QP, timed inside the tube law.

The QP is ours, handed over as arrays (:class:`~rlmpc.control.qp.CondensedQP`: H, F, C, the
offset S and the bounds), so CVXPYgen generates a solver for exactly the QP our step
solves, parametrised by e_bar (``cvxpygen_job.py``, run in CVXPYgen's own environment).
The generated code is compiled with :data:`~.programs.CVXPYGEN_LOOP`, which wraps it in the
plain tube law of Eqs. (14)-(15) and replays the recorded loop; its u and u_bar are
compared with ours at every step and must agree to :data:`AGREEMENT_TOLERANCE`.

The solver is OSQP, CVXPYgen's QP default, with ``eps_abs = eps_rel =`` :data:`OSQP_EPS`
(OSQP's embedded mode has no polishing, so only tight tolerances give our first input to
1e-6) and warm starting on; in float :data:`OSQP_EPS_FLOAT`, the primal tolerance of our
float export (1e-9 is below float's resolution of the data: OSQP then runs to its
iteration cap). The float build swaps CVXPYgen's ``cpg_float`` and OSQP's
``OSQPFloat`` to float in the build's copy of the generated code.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ...control.robust import RobustLMPC
from .builds import Outcome, run_board_program, run_host_program
from .environments import run_job
from .peer_output import PeerOutputError, field, number, numbers, texts
from .programs import CVXPYGEN_LOOP, HARNESS_H, c_table
from .replay import Replay

__all__ = ["AGREEMENT_TOLERANCE", "OSQP_EPS", "OSQP_EPS_FLOAT", "OSQP_MAX_ITER", "generate",
           "run_generated"]

AGREEMENT_TOLERANCE = 1e-6  # rad/s, u and u_bar against ours (double precision)
OSQP_EPS = 1e-9  # OSQP's absolute and relative tolerance in the generated solver
OSQP_EPS_FLOAT = 1e-5  # the same in float: the primal tolerance of our float export
OSQP_MAX_ITER = 100_000


def _job(controller: RobustLMPC, replay: Replay, code_dir: Path) -> dict[str, Any]:
    qp = controller.qp
    return {"hessian": qp.hessian.tolist(), "linear": qp.linear.tolist(),
            "constraints": qp.constraints.tolist(), "offset": qp.offset.tolist(),
            "lower": qp.lower.tolist(), "upper": qp.upper.tolist(), "solver": "OSQP",
            "solver_options": {"eps_abs": OSQP_EPS, "eps_rel": OSQP_EPS,
                               "max_iter": OSQP_MAX_ITER},
            "check_points": replay.nominal[:20].tolist(), "code_dir": str(code_dir)}


def generate(python: Path, controller: RobustLMPC, replay: Replay, folder: Path
             ) -> dict[str, Any]:
    """Generate the code into ``folder / "code"``; the job's ``status``, and for an "ok"
    one, checked field by field (:mod:`.peer_output`; another shape is a failed status),
    ``generation_s``, ``versions``, ``code_dir`` and ``cvxpy_check``: max
    |u_bar(CVXPY) - u_bar(ours)| over the first 20 steps' QPs, solved through CVXPY."""
    folder.mkdir(parents=True, exist_ok=True)
    code_dir = folder / "code"
    job = _job(controller, replay, code_dir)
    result = run_job(python, "cvxpygen", job)
    if result["status"] != "ok":
        return result
    first = controller.planner.first  # u_bar = first rows of L eta
    try:
        checks = field(result, "checks")
        if not isinstance(checks, list) or len(checks) != len(job["check_points"]):
            raise PeerOutputError(f"'checks' must be a list of {len(job['check_points'])} "
                                  "solutions")
        worst = 0.0
        for k, check in enumerate(checks):
            if field(check, "eta") is None:
                worst = float("nan")
                break
            eta = numbers(check, "eta", (first.shape[1],))
            worst = max(worst, float(np.max(np.abs(first @ eta - replay.nominal_feedback[k]))))
        checked = {"status": "ok", "generation_s": number(result, "generation_s", 0.0),
                   "versions": texts(result, "versions")}
        if not code_dir.is_dir():
            raise PeerOutputError(f"CVXPYgen left no generated code in {code_dir}")
    except PeerOutputError as e:
        return {"status": f"failed: the CVXPYgen job's result is not what it writes: {e}"}
    checked["cvxpy_check"] = {"max_abs_difference": worst, "steps": len(checks),
                              "note": "the same QPs solved through CVXPY (OSQP, same "
                                      "tolerances)"}
    checked["code_dir"] = str(code_dir)
    return checked


def _sources(code: Path) -> tuple[list[Path], list[Path]]:
    """(the generated C sources, their include folders), the example program left out."""
    c = code / "c"
    sources = [c / "src" / "cpg_workspace.c", c / "src" / "cpg_solve.c",
               c / "solver_code" / "workspace.c", *sorted((c / "solver_code" / "src").glob("*.c"))]
    includes = [c / "include", c / "solver_code", c / "solver_code" / "inc" / "public",
                c / "solver_code" / "inc" / "private"]
    return sources, includes


def _to_float(code: Path) -> None:
    """cpg_float and OSQPFloat as float in this copy of the generated code."""
    workspace = code / "c" / "include" / "cpg_workspace.h"
    text = workspace.read_text()
    if "typedef double cpg_float;" not in text:
        raise ValueError(f"{workspace} does not declare 'typedef double cpg_float;'")
    workspace.write_text(text.replace("typedef double cpg_float;", "typedef float cpg_float;"))
    configure = code / "c" / "solver_code" / "osqp_configure.h"
    text = configure.read_text()
    marker = "#define OSQP_CONFIGURE_H"
    configure.write_text(text.replace(marker, marker + "\n#define OSQP_USE_FLOAT", 1))


def _law_header(controller: RobustLMPC, eps: float) -> str:
    a, b = controller.problem.model.matrices
    first = controller.planner.first
    return ("/* The tube law's constants (rlmpc.bench.embedded.cvxpygen_peer). */\n"
            f"#define PEER_SIZE {first.shape[1]}\n#define PEER_EPS {eps!r}\n"
            f"#define PEER_MAX_ITER {OSQP_MAX_ITER}\n"
            + c_table("law_first", first) + c_table("law_gain", controller.lqr.k)
            + c_table("law_a", a) + c_table("law_b", b))


def run_generated(code: Path, controller: RobustLMPC, replay: Replay, folder: Path, *,
                  board: bool, precision: str, repeat: int) -> Outcome:
    """Build the generated code (a copy, in ``folder``) with the loop and run it."""
    copy = folder / "code"
    shutil.copytree(code, copy)
    if precision == "float":
        _to_float(copy)
    (folder / "replay.h").write_text(replay.header(
        np.hstack([replay.feedback, replay.nominal_feedback])))
    eps = OSQP_EPS_FLOAT if precision == "float" else OSQP_EPS
    (folder / "peer_law.h").write_text(_law_header(controller, eps))
    (folder / "harness.h").write_text(HARNESS_H)
    (folder / "cvxpygen_loop.c").write_text(CVXPYGEN_LOOP)
    sources, includes = _sources(copy)
    sources.append(folder / "cvxpygen_loop.c")
    includes.append(folder)
    if board:
        return run_board_program(sources, [], includes, {"REPEAT": 1}, folder / "board",
                                 replay.steps)
    return run_host_program(sources, [], includes, {"REPEAT": repeat}, folder / "host")
