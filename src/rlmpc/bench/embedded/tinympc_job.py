"""Run inside TinyMPC's own virtual environment: time TinyMPC from Python, run its closed
loop on the paper's linear model, and write its generated code.

This file is a script, not a module of rlmpc: it is run by that environment's Python
(``python tinympc_job.py JOB.json RESULT.json``), which has ``tinympc`` (and the NumPy and
SciPy its pins select) but not rlmpc, so it imports only the standard library, NumPy and
tinympc.

TinyMPC solves standard linear MPC by ADMM over N knot points x_0..x_{N-1} and inputs
u_0..u_{N-2}:

.. math::

    \\min \\sum_k x_k^T Q x_k + u_k^T R u_k \\; (+ \\text{its terminal cost})
    \\quad\\text{s.t.}\\quad x_{k+1} = A x_k + B u_k,\\;
    x_{min} \\le x_k \\le x_{max},\\; u_{min} \\le u_k \\le u_{max},

with Q and R diagonal. The job asks for three things:

* ``replay``: set x0 to each measured error of a recorded closed loop and solve, ``repeats``
  times; the time of ``set_x0`` + ``solve`` + reading the first input, per call, and the
  first inputs, iterations and solved flags of the first pass.
* ``closed_loop``: e+ = A e + B u + d with TinyMPC's first input u and the job's
  disturbance sequence d (the paper run's), from e0.
* ``codegen_dir``: TinyMPC's own code generator (``tiny_data.cpp`` and its sources with
  Eigen, as ``TinyMPC.codegen`` writes them, without building its Python module).

TinyMPC prints a line on every solve from C++ (``std::cout``). File descriptor 1 is sent to
/dev/null around the solves (Python's ``sys.stdout`` is not involved); standard error stays,
so an error message is not hidden.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import importlib.resources
import json
import os
import shutil
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """File descriptor 1 to /dev/null (C and C++ output included); restored after."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def _solver(job: dict[str, Any]) -> Any:
    import numpy as np
    import tinympc

    solver = tinympc.TinyMPC()
    arrays = {key: np.array(job[key], dtype=np.float64)
              for key in ("a", "b", "q", "r", "x_min", "x_max", "u_min", "u_max")}
    settings = dict(job.get("settings", {}))
    with _quiet_stdout():
        solver.setup(arrays["a"], arrays["b"], arrays["q"], arrays["r"], int(job["knots"]),
                     rho=float(job["rho"]), x_min=arrays["x_min"], x_max=arrays["x_max"],
                     u_min=arrays["u_min"], u_max=arrays["u_max"], **settings)
    return solver


def _replay(solver: Any, errors: list[list[float]], repeats: int) -> dict[str, Any]:
    import numpy as np

    states = [np.array(e, dtype=np.float64) for e in errors]
    fastest = [float("inf")] * len(states)
    first_inputs: list[list[float]] = []
    iterations: list[int] = []
    solved: list[int] = []
    clock = time.perf_counter
    with _quiet_stdout():
        for repeat in range(repeats):
            for k, e in enumerate(states):
                start = clock()
                solver.set_x0(e)
                u = solver.solve()["controls"]
                elapsed = clock() - start
                fastest[k] = min(fastest[k], elapsed)
                if repeat == 0:
                    first_inputs.append([float(v) for v in u])
                    iterations.append(int(solver._solver.solution.iter))
                    solved.append(int(solver._solver.solution.solved))
    return {"fastest_s": fastest, "first_inputs": first_inputs, "iterations": iterations,
            "solved": solved, "repeats": repeats}


def _closed_loop(solver: Any, job: dict[str, Any]) -> dict[str, Any]:
    import numpy as np

    a, b = np.array(job["a"]), np.array(job["b"])
    e = np.array(job["closed_loop"]["e0"], dtype=np.float64)
    errors, inputs, solved = [e.tolist()], [], []
    with _quiet_stdout():
        for d in job["closed_loop"]["disturbances"]:
            solver.set_x0(e)
            u = np.array(solver.solve()["controls"], dtype=np.float64)
            solved.append(int(solver._solver.solution.solved))
            inputs.append(u.tolist())
            e = a @ e + b @ u + np.array(d, dtype=np.float64)
            errors.append(e.tolist())
    return {"errors": errors, "inputs": inputs, "solved": solved}


def _codegen(solver: Any, folder: Path) -> dict[str, Any]:
    """TinyMPC's code generator without its Python module's build: the data files from the
    C++ generator and the sources (with Eigen) the package carries in ``codegen_src``."""
    folder.mkdir(parents=True, exist_ok=True)
    with _quiet_stdout():
        status = solver._solver.codegen(str(folder.resolve()) + os.sep, False)
    sources = importlib.resources.files("tinympc.codegen").joinpath("codegen_src")
    with importlib.resources.as_file(sources) as path:
        shutil.copytree(path, folder, dirs_exist_ok=True)
    return {"status": int(status), "dir": str(folder)}


def _run(job: dict[str, Any]) -> dict[str, Any]:
    solver = _solver(job)
    result: dict[str, Any] = {"status": "ok",
                              "versions": {"tinympc": importlib.metadata.version("tinympc"),
                                           "numpy": importlib.metadata.version("numpy")}}
    if job.get("replay"):
        result["replay"] = _replay(solver, job["replay"], int(job.get("repeats", 1)))
    if job.get("closed_loop"):
        result["closed_loop"] = _closed_loop(_solver(job), job)  # a fresh warm start
    if job.get("codegen_dir"):
        result["codegen"] = _codegen(_solver(job), Path(job["codegen_dir"]))
    return result


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: python tinympc_job.py JOB.json RESULT.json", file=sys.stderr)
        return 2
    job = json.loads(Path(argv[1]).read_text())
    try:
        result = _run(job)
    except Exception as e:  # noqa: BLE001 - reported to the benchmark as a status, with its traceback
        result = {"status": f"failed: {type(e).__name__}: {e}",
                  "traceback": traceback.format_exc()[-2000:]}
    Path(argv[2]).write_text(json.dumps(result))
    return 0 if result["status"] == "ok" else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
