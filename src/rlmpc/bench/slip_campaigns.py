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

__all__ = ["campaign_figures", "certified_campaigns", "main"]

Runner = Callable[..., object]
RUNNERS: dict[str, Runner] = {"C": run_adversarial_native, "Python": run_adversarial}


def campaign_figures(runner: Runner, problem, tube, controller, starts, steps: int,  # type: ignore[no-untyped-def]
                     mode: str, seed: int, samples: np.ndarray | None, terminal
                     ) -> dict[str, float | int]:
    """One adversary's runs from ``starts`` (and, along the eight, the start ``samples``):
    the wall-clock and CPU seconds of the runs alone and the counts
    (:class:`~rlmpc.studies.certified.CampaignCounts`)."""
    counts = CampaignCounts()
    rng = np.random.default_rng(seed)
    tic, cpu = time.perf_counter(), time.process_time()
    for i, e0 in enumerate(starts):
        runner(problem, tube, controller, e0, steps, mode, rng, counts,
               start=0 if samples is None else int(samples[i]), terminal=terminal)
    return {"wall_s": time.perf_counter() - tic, "cpu_s": time.process_time() - cpu,
            "runs": counts.runs, "steps": counts.steps, "exits": counts.exits,
            "violations": counts.violations, "qp_failures": counts.qp_failures,
            "fallbacks": counts.fallbacks, "terminal_exits": counts.terminal_exits,
            "max_gauge": counts.max_gauge}


def _adversaries(problem, tube, controller, runs: int, python_runs: int, steps: int,  # type: ignore[no-untyped-def]
                 seed: int, samples: np.ndarray | None, terminal
                 ) -> dict[str, dict[str, dict[str, float | int]]]:
    """Per adversary and per step (C, and Python on the first ``python_runs``) the figures
    of :func:`campaign_figures`, every adversary from the same initial errors."""
    starts = initial_errors(tube, runs, np.random.default_rng(seed))
    out: dict[str, dict[str, dict[str, float | int]]] = {}
    for mode in ADVERSARIES:
        out[mode] = {}
        for where, count in (("C", runs), ("Python", min(python_runs, runs))):
            if count:
                out[mode][where] = campaign_figures(RUNNERS[where], problem, tube, controller,
                                                    starts[:count], steps, mode, seed,
                                                    None if samples is None
                                                    else samples[:count], terminal)
    return out


def certified_campaigns(runs: int = 1000, eight_runs: int = 1000, eight_steps: int = 200,
                        lap_runs: int = 100, seed: int = 0, python_runs: int = 0
                        ) -> dict[str, dict[str, object]]:
    """The certified circle's campaign (``runs`` x 160 steps per adversary), the certified
    eight's (``eight_runs`` x ``eight_steps``, start samples spread over the lap) and its
    whole-lap one (``lap_runs`` x :data:`~rlmpc.studies.certified.EIGHT_LAP` from sample 0
    on), each a block with its design's seconds (``design_s``, Z's gauge table included;
    the eight's lap shares the eight's design and reports 0), ``runs``, ``steps`` and ``adversaries``
    (:func:`_adversaries`); a block with no runs is left out."""
    blocks: dict[str, dict[str, object]] = {}
    if runs:
        tic = time.perf_counter()
        problem, tube, controller = certified_controller()
        _ = controller.tube.z.gauge_table  # built at the first run else: the design's
        design = time.perf_counter() - tic
        blocks["circle"] = {"design_s": design, "runs": runs, "steps": 160,
                            "adversaries": _adversaries(problem, tube, controller, runs,
                                                        python_runs, 160, seed, None, None)}
    if eight_runs or lap_runs:
        tic = time.perf_counter()
        problem, tube, controller = certified_eight_controller()
        _ = controller.tube.z.gauge_table
        design = time.perf_counter() - tic
        for name, count, steps in (("eight", eight_runs, eight_steps),
                                   ("eight_lap", lap_runs, EIGHT_LAP)):
            if not count:
                continue
            samples = eight_starts(problem, count, steps)
            blocks[name] = {"design_s": design, "runs": count, "steps": steps,
                            "adversaries": _adversaries(problem, tube, controller, count,
                                                        python_runs, steps, seed, samples,
                                                        tube.terminal)}
            design = 0.0
    return blocks


_TITLES = {"circle": "certified circle", "eight": "certified eight",
           "eight_lap": "certified eight (whole lap)"}


def _report(name: str, block: dict[str, object]) -> None:
    print(f"{_TITLES[name]}, {block['steps']} steps a run: design {block['design_s']:.1f} s",
          flush=True)
    for mode, per_step in block["adversaries"].items():  # type: ignore[attr-defined]
        for where, c in per_step.items():
            print(f"  {mode:13} {where:6} {c['runs']} runs x {c['steps'] // max(c['runs'], 1)} "
                  f"steps: {c['wall_s']:.2f} s ({c['cpu_s']:.2f} s CPU); exits {c['exits']}, "
                  f"violations {c['violations']}, QP failures {c['qp_failures']}, fallbacks "
                  f"{c['fallbacks']}, terminal exits {c['terminal_exits']}, max gauge "
                  f"{c['max_gauge']:.6f}", flush=True)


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
    blocks = certified_campaigns(args.runs, args.eight_runs, args.eight_steps, args.lap_runs,
                                 args.seed, args.python_runs)
    for name, block in blocks.items():
        _report(name, block)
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
