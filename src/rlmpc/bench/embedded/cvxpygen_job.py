"""Run inside CVXPYgen's own virtual environment: write C code for robust LMPC's nominal QP.

This file is a script, not a module of rlmpc: it is run by that environment's Python
(``python cvxpygen_job.py JOB.json``), which has ``cvxpygen`` and its ``cvxpy`` but not
rlmpc, so it imports neither rlmpc nor anything outside the standard library, NumPy, CVXPY
and CVXPYgen. The job gives the QP of :class:`rlmpc.control.qp.CondensedQP` as arrays:

.. math::

    \\min_\\eta \\tfrac12 \\eta^T H \\eta + (F \\bar e)^T \\eta \\quad\\text{s.t.}\\quad
    \\underline c - S \\bar e \\le C \\eta \\le \\bar c - S \\bar e

with ``e_bar`` a ``cp.Parameter(3)``, so the problem is DPP and CVXPYgen generates a solver
whose only input is e_bar (the QP's data are computed from it in the generated C, as in
ours). The script solves the problem through CVXPY at the job's check points (the
reference the generated C is compared with), generates the code with the job's solver and
settings, and writes a JSON result. Every failure is a ``status`` in that result, never a
traceback only.
"""

from __future__ import annotations

import importlib.metadata
import json
import sys
import time
import traceback
from pathlib import Path
from typing import Any


def _run(job: dict[str, Any]) -> dict[str, Any]:
    import cvxpy as cp
    import numpy as np
    from cvxpygen import cpg

    hessian = np.array(job["hessian"], dtype=np.float64)
    linear = np.array(job["linear"], dtype=np.float64)
    constraints = np.array(job["constraints"], dtype=np.float64)
    offset = np.array(job["offset"], dtype=np.float64)
    lower = np.array(job["lower"], dtype=np.float64)
    upper = np.array(job["upper"], dtype=np.float64)
    size = hessian.shape[0]
    nominal = cp.Parameter(linear.shape[1], name="e_bar")
    eta = cp.Variable(size, name="eta")
    # H is symmetric positive definite (the condensed QP's Hessian): psd_wrap skips CVXPY's
    # eigenvalue check, which the generated code does not repeat either.
    cost = 0.5 * cp.quad_form(eta, cp.psd_wrap(hessian)) + (linear @ nominal) @ eta
    rows = constraints @ eta
    problem = cp.Problem(cp.Minimize(cost), [rows >= lower - offset @ nominal,
                                             rows <= upper - offset @ nominal])
    solver = job["solver"]
    options = dict(job.get("solver_options", {}))
    checks = []
    for e in job["check_points"]:
        nominal.value = np.array(e, dtype=np.float64)
        problem.solve(solver=solver, **options)
        checks.append({"status": problem.status,
                       "eta": None if eta.value is None else [float(v) for v in eta.value]})
    code_dir = Path(job["code_dir"])
    start = time.perf_counter()
    cpg.generate_code(problem, code_dir=str(code_dir), solver=solver,
                      solver_opts=options or None, prefix=job.get("prefix", ""),
                      wrapper=False)
    generation = time.perf_counter() - start
    return {"status": "ok", "generation_s": generation, "checks": checks,
            "versions": {name: importlib.metadata.version(name)
                         for name in ("cvxpygen", "cvxpy", "osqp", "numpy")},
            "variables": size, "rows": int(constraints.shape[0])}


def main(argv: list[str]) -> int:
    if len(argv) != 3:
        print("usage: python cvxpygen_job.py JOB.json RESULT.json", file=sys.stderr)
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
