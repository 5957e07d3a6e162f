"""Timing of the campaigns on the exact slipping robot: the certified tubes' campaigns
(rlmpc.studies.certified) and the attacks on the funnel certificates
(rlmpc.studies.slip_attack), in C and, on request, in Python.

    python -m rlmpc.bench.slip_campaigns [--runs 1000] [--eight-runs 1000]
        [--eight-steps 200] [--lap-runs 100] [--attack-runs 1000] [--python-runs 0]

Prints the design's seconds, then per adversary the wall-clock and CPU seconds of the runs
(on a shared machine the CPU seconds are the steadier figure) and the counts.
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
from ..studies.slip_runs import ADVERSARIES

__all__ = ["main"]

Runner = Callable[..., object]


def _timed(runner: Runner, problem, tube, controller, starts, steps, mode: str,  # type: ignore[no-untyped-def]
           seed: int, samples: np.ndarray | None, terminal
           ) -> tuple[tuple[float, float], CampaignCounts]:
    counts = CampaignCounts()
    rng = np.random.default_rng(seed)
    tic, cpu = time.perf_counter(), time.process_time()
    for i, e0 in enumerate(starts):
        runner(problem, tube, controller, e0, steps, mode, rng, counts,
               start=0 if samples is None else int(samples[i]), terminal=terminal)
    return (time.perf_counter() - tic, time.process_time() - cpu), counts


def _report(name: str, design: float,
            rows: list[tuple[str, str, tuple[float, float], CampaignCounts]]) -> None:
    print(f"{name}: design {design:.1f} s", flush=True)
    for mode, where, (seconds, cpu), c in rows:
        print(f"  {mode:13} {where:6} {c.runs} runs x {c.steps // max(c.runs, 1)} steps: "
              f"{seconds:.2f} s ({cpu:.2f} s CPU); exits {c.exits}, violations {c.violations}, "
              f"QP failures "
              f"{c.qp_failures}, fallbacks {c.fallbacks}, terminal exits {c.terminal_exits}, "
              f"max gauge {c.max_gauge:.6f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rlmpc.bench.slip_campaigns")
    parser.add_argument("--runs", type=int, default=1000, help="circle runs per adversary")
    parser.add_argument("--eight-runs", type=int, default=1000)
    parser.add_argument("--eight-steps", type=int, default=200)
    parser.add_argument("--lap-runs", type=int, default=100, help="whole-lap runs on the eight")
    parser.add_argument("--attack-runs", type=int, default=1000,
                        help="runs per adversary against each funnel certificate")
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
    for mode in ADVERSARIES:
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
            for mode in ADVERSARIES:
                for where, runner in runners:
                    count = runs if where == "C" else min(args.python_runs, runs)
                    seconds, counts = _timed(runner, problem, tube, controller, starts[:count],
                                             steps, mode, args.seed, samples, tube.terminal)
                    rows.append((mode, where, seconds, counts))
            _report(f"certified eight, {steps} steps a run", design, rows)
            design = 0.0
    if args.attack_runs:
        _attacks(args.attack_runs, args.python_runs, args.seed)
    return 0


def _attacks(runs: int, python_runs: int, seed: int) -> None:
    """The attacks of ``python -m rlmpc.studies.slip_attack`` (its default certificates)."""
    from importlib import resources

    from ..model.problem import paper_problem
    from ..studies import build
    from ..studies.scenario import load_scenario
    from ..studies.slip_attack import ADVERSARIES, attack, attack_native
    from ..studies.slip_certificate import PAPER_START, certify_circle, certify_periodic

    tic = time.perf_counter()
    circle = paper_problem("zoh")
    certificates = [("funnel on the paper circle", circle,
                     certify_circle(circle, 0.02, PAPER_START), 160)]
    with resources.as_file(resources.files("rlmpc") / "scenarios" / "figure_eight.toml") as path:
        eight = build.problem(load_scenario(path))
    periodic = certify_periodic(eight, 0.01, (0.02, 0.02, 0.05))
    certificates.append(("periodic funnel on the figure-eight", eight, periodic,
                         len(periodic.funnel.sets) - 1))
    for _, _, certificate, _ in certificates:  # the climbing tables, built once
        for k in range(len(certificate.funnel.sets) + 1):
            z = certificate.tube(k)[1]
            if z.order and z.half_gauge_directions.shape[1] >= 4096:
                _ = z.gauge_table
    print(f"funnel certificates: design {time.perf_counter() - tic:.1f} s", flush=True)
    for name, problem, certificate, steps in certificates:
        print(f"{name}, {steps} steps a run:", flush=True)
        for adversary in ADVERSARIES:
            for where, runner, count in (("C", attack_native, runs),
                                         ("Python", attack, python_runs)):
                if not count:
                    continue
                wall, cpu = time.perf_counter(), time.process_time()
                c = runner(problem, certificate, adversary, count, steps, seed)
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
                if c is None:
                    continue
                print(f"  {adversary:13} {where:6} {c.runs} runs: {wall:.2f} s ({cpu:.2f} s "
                      f"CPU); exits {c.exits}, violations {c.violations}, max gauge "
                      f"{c.max_gauge:.6f}", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
