"""LMPC against standard MPC, both exported (``rlmpc export``), each timed in a C loop on the
bench's ``stress`` scenario.

The two controllers are the bench's ``lmpc`` and ``mpc`` entries (``build_controller`` with the
paper's network: Laguerre a = 0.9, N = [2, 2], 4 decision variables; the pulse basis, 2 Np =
30), on the same C step and the same DAQP. Each one's Python step first runs the scenario's
closed loop on the linear plant (:class:`~rlmpc.bench.loops.Loop`: episodes of 40 steps from
the corners of E - Z, disturbances seeded as the native entries'), and its measured errors,
episode starts and commands are written to a file; a C program linked against the export's
library replays them ``repeats`` times, resetting at every episode start, and times each
``<prefix>controller_step`` alone. The statistic is the exported step's
(:mod:`rlmpc.bench.exported`): per step the fastest repeat, the median over the steps. The
program also reports the worst difference of its commands from the Python step's, so a
timing of a step that computed something else cannot pass unnoticed. The two programs run
in alternating rounds (a change in the load of a shared machine affects both alike) and each
controller's figure is the median of its rounds.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from ..control.controller import LMPC
from ..control.robust import RobustLMPC
from ..studies.experiment import ExperimentConfig, build_controller
from .c_timing import TIMING_C
from .loops import Loop
from .scenarios import BenchScenario

__all__ = ["PAIR", "PAIR_PROGRAM", "exported_pair", "exported_replay"]

PAIR = ("lmpc", "mpc")  # the exported controllers, LMPC first
_ROUNDS = 3  # alternating rounds of the two programs

PAIR_PROGRAM = TIMING_C + r"""
#include "rlmpc_controller.h"

static rlmpc_controller_workspace ws;

/* file: int steps, repeats, compared; per step [episode start (1/0), e (3), the Python
   step's outputs (compared)] as doubles. Prints the median over the steps of each step's
   fastest repeat (s), the worst |output - Python's| and the failed calls. */
int main(int argc, char **argv) {
    int head[3], steps, repeats, compared, k, i, repeat, failures = 0;
    size_t width;
    double *data, *fastest, worst = 0.0, t0, t1;
    c_float e[RLMPC_STATES];
    rlmpc_step_result result;
    FILE *file = argc > 1 ? fopen(argv[1], "rb") : NULL;
    if (file == NULL || fread(head, sizeof(int), 3, file) != 3) return 2;
    steps = head[0]; repeats = head[1]; compared = head[2];
    width = (size_t)(1 + RLMPC_STATES + compared);
    data = malloc(sizeof(double) * (size_t)steps * width);
    fastest = malloc(sizeof(double) * (size_t)steps);
    if (data == NULL || fastest == NULL ||
        fread(data, sizeof(double), (size_t)steps * width, file) != (size_t)steps * width)
        return 2;
    fclose(file);
    if (rlmpc_controller_init(&ws) != RLMPC_OK) return 3;
    for (repeat = 0; repeat < repeats; ++repeat) {
        for (k = 0; k < steps; ++k) {
            const double *row = data + (size_t)k * width;
            for (i = 0; i < RLMPC_STATES; ++i) e[i] = (c_float)row[1 + i];
            if (row[0] != 0.0 && rlmpc_controller_reset(&ws, e, NULL, 0) != RLMPC_OK) return 3;
            t0 = now();
            failures += rlmpc_controller_step(&ws, e, &result) != RLMPC_OK;
            t1 = now();
            if (repeat == 0 || t1 - t0 < fastest[k]) fastest[k] = t1 - t0;
            for (i = 0; i < compared; ++i) {
                double d = (double)result.outputs[i] - row[1 + RLMPC_STATES + i];
                if (d < 0) d = -d;
                if (!(d <= worst)) worst = d; /* a NaN is the worst */
            }
        }
    }
    qsort(fastest, (size_t)steps, sizeof(double), by_value);
    printf("median %.9e worst %.17g failures %d\n", fastest[steps / 2], worst, failures);
    return 0;
}
"""


def _closed_loop(controller: LMPC | RobustLMPC, scenario: BenchScenario, steps: int,
                 seed: int) -> np.ndarray:
    """Per step of the Python step's closed loop: [episode start, e, w, u]."""
    loop = Loop("exported", controller, scenario, seed, None)
    rows = []
    for _ in range(steps):
        e = loop.error()
        start = float(loop.k == 0)
        step = controller.step(e)
        rows.append(np.concatenate([[start], e, step.wheel_speeds, step.feedback]))
        loop.advance(step)
    return np.array(rows)


def _built(name: str, scenario: BenchScenario, work: Path, steps: int, repeats: int,
           seed: int) -> tuple[Path, Path, float] | str:
    """The C program of ``name`` exported, its data file and the export's test tolerance;
    or why not."""
    from ..export.codegen import export_controller

    controller = build_controller(name, scenario.problem, ExperimentConfig(), native=False)
    assert isinstance(controller, (LMPC, RobustLMPC))  # no slip estimation: the bare one
    out = work / name
    summary = export_controller(controller, out, off_model=False)
    rows = _closed_loop(controller, scenario, steps, seed)
    data = work / f"{name}.bin"
    with open(data, "wb") as file:
        np.array([steps, repeats, rows.shape[1] - 4], dtype=np.intc).tofile(file)
        np.ascontiguousarray(rows, dtype=np.float64).tofile(file)
    built = subprocess.run(["make", "-s", "-j2", "-C", str(out), "lib"], capture_output=True,
                           text=True, timeout=600, check=False)
    if built.returncode != 0:
        return f"the {name} export did not build: {built.stderr[-300:]}"
    (out / "pair.c").write_text(PAIR_PROGRAM)
    program = out / "build" / "pair"
    linked = subprocess.run(
        ["cc", "-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", f"-I{out / 'include'}",
         f"-I{out / 'daqp' / 'include'}", str(out / "pair.c"),
         str(out / "build" / "librlmpc_controller.a"), "-lm", "-o", str(program)],
        capture_output=True, text=True, timeout=600, check=False)
    if linked.returncode != 0:
        return f"the {name} timing program did not build: {linked.stderr[-300:]}"
    return program, data, float(summary["test_tolerance"])


def _timed(names: tuple[str, ...], scenario: BenchScenario, repeats: int,
           seed: int) -> tuple[dict[str, float], dict[str, float], int] | str:
    """Each of ``names`` exported and timed on ``scenario``'s closed loop in alternating
    rounds: (median over its rounds of the statistic, worst difference, steps), or why not."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        return "needs cc and make"
    steps = 4 * scenario.episode_steps  # every corner of the scenario once
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        programs = {}
        for name in names:
            made = _built(name, scenario, work, steps, repeats, seed)
            if isinstance(made, str):
                return made
            programs[name] = made
        medians: dict[str, list[float]] = {name: [] for name in names}
        worst: dict[str, float] = {}
        for _ in range(_ROUNDS):
            for name, (program, data, tolerance) in programs.items():
                run = subprocess.run([str(program), str(data)], capture_output=True,
                                     text=True, timeout=600, check=False)
                fields = run.stdout.split()
                if run.returncode != 0 or len(fields) != 6:
                    return (f"the {name} timing program failed "
                            f"({run.returncode}): {run.stdout[-300:]}")
                if int(fields[5]) != 0 or not float(fields[3]) <= tolerance:
                    return (f"the exported {name} disagreed with its Python step: "
                            f"{run.stdout.strip()} (tolerance {tolerance:.3g})")
                medians[name].append(float(fields[1]))
                worst[name] = max(worst.get(name, 0.0), float(fields[3]))
    return {name: median(values) for name, values in medians.items()}, worst, steps


def exported_pair(scenario: BenchScenario, repeats: int, seed: int) -> dict[str, Any]:
    """The exported LMPC's and standard MPC's step on ``scenario`` in C loops (module
    docstring), in s, and their ratio; reported as missing (with the reason) where no C
    compiler or make is found, or where a program failed or disagreed with its Python step
    beyond the export's own test tolerance."""
    timed = _timed(PAIR, scenario, repeats, seed)
    if isinstance(timed, str):
        return {"missing": timed}
    figures, worst, steps = timed
    return {
        **{f"{name}_median_step_s": figures[name] for name in PAIR},
        **{f"{name}_worst_difference": worst[name] for name in PAIR},
        "mpc_over_lmpc": figures["mpc"] / figures["lmpc"],
        "steps": steps, "repeats": repeats, "rounds": _ROUNDS,
        "note": f"the {scenario.name} scenario's closed loop of each controller's Python step "
                "(episodes from the corners of E - Z) replayed by its export; median over the "
                "steps of each step's fastest repeat, median of the alternating rounds"}


def exported_replay(name: str, scenario: BenchScenario, repeats: int,
                    seed: int) -> dict[str, Any]:
    """One exported controller (``name`` of ``build_controller``) timed on ``scenario``'s
    closed loop as the pair is, in s: the loop :func:`rlmpc.bench.floor.c_floor` replays
    DAQP alone on for robust LMPC (the same seed: the same QPs); missing, with why, as the
    pair's."""
    timed = _timed((name,), scenario, repeats, seed)
    if isinstance(timed, str):
        return {"missing": timed}
    figures, worst, steps = timed
    return {"median_step_s": figures[name], "worst_difference": worst[name], "steps": steps,
            "repeats": repeats, "rounds": _ROUNDS,
            "note": f"{name} exported, replaying its Python step's closed loop of the "
                    f"{scenario.name} scenario; median over the steps of each step's fastest "
                    "repeat, median of the rounds"}
