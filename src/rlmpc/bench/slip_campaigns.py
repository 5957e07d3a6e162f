"""Timing of the certified campaigns on the exact slipping robot (rlmpc.studies.certified):
the design, then the runs per adversary, in C where the step is and in Python on request.

    python -m rlmpc.bench.slip_campaigns [--runs 1000] [--eight-runs 1000]
        [--eight-steps 200] [--lap-runs 100] [--python-runs 0]

Prints one line per campaign: the design's seconds, each adversary's seconds and counts.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from ..studies.certified import (
    EIGHT_LAP,
    CampaignCounts,
    certified_controller,
    certified_eight_controller,
    eight_starts,
    initial_errors,
    run_adversarial,
    run_adversarial_native,
)

__all__ = ["main"]

Runner = Callable[..., object]


def _timed(runner: Runner, problem, tube, controller, starts, steps, mode: str,  # type: ignore[no-untyped-def]
           seed: int, samples: np.ndarray | None, terminal) -> tuple[float, CampaignCounts]:
    counts = CampaignCounts()
    rng = np.random.default_rng(seed)
    tic = time.perf_counter()
    for i, e0 in enumerate(starts):
        runner(problem, tube, controller, e0, steps, mode, rng, counts,
               start=0 if samples is None else int(samples[i]), terminal=terminal)
    return time.perf_counter() - tic, counts


def _report(name: str, design: float, rows: list[tuple[str, str, float, CampaignCounts]]) -> None:
    print(f"{name}: design {design:.1f} s", flush=True)
    for mode, where, seconds, c in rows:
        print(f"  {mode:9} {where:6} {c.runs} runs x {c.steps // max(c.runs, 1)} steps: "
              f"{seconds:.2f} s; exits {c.exits}, violations {c.violations}, QP failures "
              f"{c.qp_failures}, fallbacks {c.fallbacks}, terminal exits {c.terminal_exits}, "
              f"max gauge {c.max_gauge:.6f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rlmpc.bench.slip_campaigns")
    parser.add_argument("--runs", type=int, default=1000, help="circle runs per adversary")
    parser.add_argument("--eight-runs", type=int, default=1000)
    parser.add_argument("--eight-steps", type=int, default=200)
    parser.add_argument("--lap-runs", type=int, default=100, help="whole-lap runs on the eight")
    parser.add_argument("--python-runs", type=int, default=0,
                        help="also this many runs per adversary with the Python loop")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    runners: list[tuple[str, Runner]] = [("C", run_adversarial_native)]
    if args.python_runs:
        runners.append(("Python", run_adversarial))
    tic = time.perf_counter()
    problem, tube, controller = certified_controller()
    design = time.perf_counter() - tic
    starts = initial_errors(tube, args.runs, np.random.default_rng(args.seed))
    rows = []
    for mode in ("bang_bang", "greedy"):
        for where, runner in runners:
            count = args.runs if where == "C" else args.python_runs
            seconds, counts = _timed(runner, problem, tube, controller, starts[:count], 160,
                                     mode, args.seed, None, None)
            rows.append((mode, where, seconds, counts))
    _report("certified circle, 160 steps a run", design, rows)
    if args.eight_runs or args.lap_runs:
        tic = time.perf_counter()
        problem, tube, controller = certified_eight_controller()
        design = time.perf_counter() - tic
        for runs, steps in ((args.eight_runs, args.eight_steps), (args.lap_runs, EIGHT_LAP)):
            if not runs:
                continue
            starts = initial_errors(tube, runs, np.random.default_rng(args.seed))
            samples = eight_starts(problem, runs, steps)
            rows = []
            for mode in ("bang_bang", "greedy"):
                for where, runner in runners:
                    count = runs if where == "C" else min(args.python_runs, runs)
                    seconds, counts = _timed(runner, problem, tube, controller, starts[:count],
                                             steps, mode, args.seed, samples, tube.terminal)
                    rows.append((mode, where, seconds, counts))
            _report(f"certified eight, {steps} steps a run", design, rows)
            design = 0.0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
