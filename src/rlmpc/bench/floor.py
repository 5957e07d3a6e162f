"""The floor in C: DAQP alone on robust LMPC's QPs, timed in a C loop as the exported step is.

DAQP's own timer (``solve_time``, what ``daqp_inside`` reports) covers ``daqp_solve``'s
active-set iterations and the recovery of x from the least-distance problem, not
``daqp_update_ldp``, which forms that problem's data from the new linear term and bounds
(``v = R^-T f``, ``d = bounds - M v`` row-scaled, the bound and unconstrained-optimum checks).
A solver call cannot skip that update when f and the bounds change, so the honest floor of a
step is update + solve. This module times both in one C program, on the QPs of the
scenario's closed loop (a shadow robust LMPC's e_bar, as :class:`~rlmpc.bench.loops.DaqpFloor`
draws them): per call the fastest of ``repeats`` replays, and the median over the calls, the
statistic of the exported step (:mod:`rlmpc.bench.exported`).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..control.qp import TimeVaryingQP
from ..control.robust import RobustLMPC
from .c_timing import TIMING_C
from .loops import Loop
from .scenarios import BenchScenario

__all__ = ["FLOOR_PROGRAM", "c_floor"]

FLOOR_PROGRAM = TIMING_C + r"""
#include "api.h"
#include "constants.h"
#include "daqp.h"
#include "utils.h"

/* file: int n, m, calls, repeats; double iter_limit, primal_tol; H (n x n), A (m x n);
   per call [f (n); lower (m); upper (m)]. Prints the medians over the calls of each call's
   fastest repeat: update + solve, and DAQP's own solve_time (0 unless built with PROFILING,
   whose timer then runs inside the update + solve); and the failures. */
int main(int argc, char **argv) {
    int head[4], n, m, calls, repeats, call, repeat, failures = 0;
    double set[2], *h, *a, *data, *both, *inside, t0, t1;
    FILE *file = argc > 1 ? fopen(argv[1], "rb") : NULL;
    DAQPProblem qp = {0};
    DAQPWorkspace work = {0};
    DAQPResult res = {0};
    c_float setup_time = 0;
    if (file == NULL || fread(head, sizeof(int), 4, file) != 4 ||
        fread(set, sizeof(double), 2, file) != 2) return 2;
    n = head[0]; m = head[1]; calls = head[2]; repeats = head[3];
    h = malloc(sizeof(double) * (size_t)(n * n));
    a = malloc(sizeof(double) * (size_t)(m * n));
    data = malloc(sizeof(double) * (size_t)calls * (size_t)(n + 2 * m));
    both = malloc(sizeof(double) * (size_t)calls);
    inside = malloc(sizeof(double) * (size_t)calls);
    res.x = malloc(sizeof(double) * (size_t)n);
    res.lam = malloc(sizeof(double) * (size_t)m);
    if (fread(h, sizeof(double), (size_t)(n * n), file) != (size_t)(n * n) ||
        fread(a, sizeof(double), (size_t)(m * n), file) != (size_t)(m * n) ||
        fread(data, sizeof(double), (size_t)calls * (size_t)(n + 2 * m), file) !=
            (size_t)calls * (size_t)(n + 2 * m)) return 2;
    fclose(file);
    qp.n = n; qp.m = m; qp.ms = 0; qp.H = h; qp.A = a;
    qp.f = data; qp.blower = data + n; qp.bupper = data + n + m;
    qp.sense = calloc((size_t)m, sizeof(int)); /* every row an inactive inequality */
    if (setup_daqp(&qp, &work, &setup_time) < 0) return 3;
    work.settings->iter_limit = (int)set[0];
    work.settings->primal_tol = set[1];
    for (repeat = 0; repeat < repeats; ++repeat) {
        for (call = 0; call < calls; ++call) {
            double *row = data + (size_t)call * (size_t)(n + 2 * m);
            qp.f = row; qp.blower = row + n; qp.bupper = row + n + m;
            t0 = now();
            daqp_update_ldp(DAQP_UPDATE_v | DAQP_UPDATE_d, &work, &qp);
            daqp_solve(&res, &work);
            t1 = now();
            if (repeat == 0 || t1 - t0 < both[call]) both[call] = t1 - t0;
            if (repeat == 0 || res.solve_time < inside[call]) inside[call] = res.solve_time;
            if (repeat == 0) failures += res.exitflag != 1;
        }
    }
    qsort(both, (size_t)calls, sizeof(double), by_value);
    qsort(inside, (size_t)calls, sizeof(double), by_value);
    printf("update_solve %.9e inside %.9e failures %d\n", both[calls / 2], inside[calls / 2],
           failures);
    free_daqp_workspace(&work);
    return 0;
}
"""


def _closed_loop_qps(scenario: BenchScenario, steps: int,
                     seed: int) -> tuple[Any, list[np.ndarray]]:
    """The QP of robust LMPC and [f; lower; upper] of each of ``steps`` steps of its closed
    loop (the shadow's e_bar, as the bench's floor draws it)."""
    shadow = Loop("shadow", RobustLMPC(scenario.problem), scenario, seed, None)
    qp = shadow.controller.qp
    rows = []
    for _ in range(steps):
        e = shadow.error()
        f, lower, upper = qp.data(shadow.controller.nominal)
        rows.append(np.concatenate([f, lower, upper]))
        shadow.advance(shadow.controller.step(e))
    return qp, rows


def c_floor(scenario: BenchScenario, steps: int, repeats: int, seed: int) -> dict[str, Any]:
    """DAQP's update + solve and its own solve time in a C loop (module docstring), in s;
    reported as missing (with the reason) where no C compiler is found or the scenario's QP
    is time-varying."""
    from ..export.codegen import DAQP_CFLAGS, native_sources

    if shutil.which("cc") is None:
        return {"missing": "needs cc"}
    qp, rows = _closed_loop_qps(scenario, steps, seed)
    if isinstance(qp, TimeVaryingQP):
        return {"missing": "a time-varying QP (its windows change H and C)"}
    _, daqp = native_sources()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        (work / "floor.c").write_text(FLOOR_PROGRAM)
        with open(work / "qps.bin", "wb") as out:
            np.array([qp.size, qp.lower.size, len(rows), repeats], dtype=np.intc).tofile(out)
            np.array([qp.max_iterations, qp.primal_tolerance], dtype=np.float64).tofile(out)
            np.ascontiguousarray(qp.hessian, dtype=np.float64).tofile(out)
            np.ascontiguousarray(qp.constraints, dtype=np.float64).tofile(out)
            np.ascontiguousarray(rows, dtype=np.float64).tofile(out)
        sources = sorted(str(p) for p in (daqp / "src").glob("*.c"))
        outputs = []
        for flags in ([], ["-DPROFILING"]):  # update + solve untimed inside; DAQP's timer
            program = work / ("floor" + "".join(flags))
            built = subprocess.run(
                ["cc", *DAQP_CFLAGS.split(), *flags, f"-I{daqp / 'include'}",
                 str(work / "floor.c"), *sources, "-lm", "-o", str(program)],
                capture_output=True, text=True, timeout=600, check=False)
            if built.returncode != 0:
                return {"missing": f"the floor program did not build: {built.stderr[-300:]}"}
            run = subprocess.run([str(program), str(work / "qps.bin")], capture_output=True,
                                 text=True, timeout=600, check=False)
            fields = run.stdout.split()
            if run.returncode != 0 or len(fields) != 6:
                return {"missing": f"the floor program failed ({run.returncode}): "
                                   f"{run.stdout[-300:]}"}
            outputs.append(fields)
    untimed, timed = outputs
    return {"update_solve_s": float(untimed[1]), "inside_s": float(timed[3]),
            "failures": int(untimed[5]), "calls": len(rows), "repeats": repeats,
            "note": "DAQP on robust LMPC's QPs of the closed loop, in a C loop: "
                    "daqp_update_ldp (f and bounds) + daqp_solve, and DAQP's own solve_time "
                    "(which leaves the update out); median over the calls of each call's "
                    "fastest repeat"}
