"""Adversarial slip against a slip certificate (:mod:`rlmpc.studies.slip_certificate`).

The robot is stepped exactly (:meth:`rlmpc.model.robot.DifferentialDriveRobot.step`) under
the certified controller, and at every sample the slip of each wheel is chosen in
``[ibar - delta, ibar + delta]`` by an adversary (those of :mod:`rlmpc.studies.certified`,
and a random search):

- ``"bang_bang"``: each wheel at one end of its interval, drawn at random per sample;
- ``"greedy"``: of the four corner slips, the one that maximises the gauge of the next
  error in the next tube set (the robot stepped for each, exactly); one sample in ten a
  random corner instead, so that the runs from one start differ;
- ``"random_search"``: of 16 slips drawn uniformly in the box, the one that maximises that
  gauge.

A run counts tube exits (e(k) outside e_bar(k) + Z_k, gauge above 1 + 1e-9), violations (e
outside E, a wheel command beyond the limits; nothing is clipped) and the largest gauge.
With ``controller`` (the online controller of the certificate,
:func:`rlmpc.studies.funnel_run.certified_controller`) the commands are that controller's
steps instead of the certificate's own law, and a run also counts its steps that were not
OPTIMAL (``failures``) and those whose command the guard moved (``saturated``).
Measure with::

    python -m rlmpc.studies.slip_attack
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.error_model import pose_from_error, tracking_error
from ..model.problem import TrackingProblem
from .slip_certificate import CircleCertificate, PeriodicCertificate

__all__ = ["ADVERSARIES", "AttackCounts", "attack", "convergence", "settling_time"]

ADVERSARIES = ("bang_bang", "greedy", "random_search")
SEARCH_SAMPLES = 16  # slips tried per sample by the random search
GREEDY_EXPLORATION = 0.1  # share of samples the greedy adversary plays a random corner


@dataclass
class AttackCounts:
    runs: int = 0
    steps: int = 0
    exits: int = 0
    violations: int = 0
    max_gauge: float = 0.0
    seconds: float = 0.0
    failures: int = 0
    saturated: int = 0


def attack(problem: TrackingProblem, certificate: CircleCertificate | PeriodicCertificate,
           adversary: str, runs: int, steps: int, seed: int = 0,
           controller: Any = None,
           progress: Callable[[], object] | None = None) -> AttackCounts:
    """``runs`` runs of ``steps`` samples (module docstring), at sample 0 from e(0) in the
    certificate's start set e_bar(0) + Z_0: its vertices first, then drawn uniformly (one
    point when Z_0 = {0})."""
    if adversary not in ADVERSARIES:
        raise ParameterError(f"adversary must be one of {', '.join(ADVERSARIES)}, got "
                             f"{adversary!r}")
    tic = time.perf_counter()
    model, robot = problem.model, problem.model.robot
    rng = np.random.default_rng(seed)
    delta = certificate.slip_spread
    nominal_slip = robot.nominal_slip
    corners = [nominal_slip + delta * np.array(s) for s in itertools.product((-1.0, 1.0),
                                                                             repeat=2)]
    limit = problem.wheel_speed_bounds[1]
    counts = AttackCounts()
    if isinstance(certificate, PeriodicCertificate) and steps > len(certificate.funnel.sets) - 1:
        raise ParameterError(f"steps must be at most the period "
                             f"({len(certificate.funnel.sets) - 1}), got {steps}")
    start_centre, start_set = certificate.tube(0)
    corner_starts = [start_centre + start_set.center + start_set.generators @ np.array(s)
                     for s in itertools.product((-1.0, 1.0), repeat=start_set.order)]

    def gauge(k: int, e: np.ndarray) -> float:
        centre, z = certificate.tube(k)
        if z.order == 0:  # Z_0 = {0}: e(0) = e_bar(0)
            return 0.0 if np.array_equal(e, centre + z.center) else np.inf
        return float(z.gauge(e - centre))

    for run in range(runs):
        if run < len(corner_starts):
            e = corner_starts[run].copy()
        else:
            e = start_centre + start_set.sample(rng, 1, False)[0]
        pose = pose_from_error(model.reference.pose(0.0), e)
        if controller is not None:
            controller.reset(e)
        for k in range(steps):
            g = gauge(k, e)
            counts.max_gauge = max(counts.max_gauge, g)
            counts.exits += g > 1.0 + 1e-9
            counts.violations += bool(np.any(np.abs(e) > problem.error_limit))
            if controller is not None:
                step = controller.step(e)
                wheels = step.wheel_speeds
                counts.failures += step.status != 0
                counts.saturated += bool(step.saturated)
            elif isinstance(certificate, CircleCertificate):
                u = certificate.command(k, e)
                wheels = model.feedforward + u
            else:
                u = certificate.gain @ e
                wheels = model.feedforward_along(k, 1)[0] + u
            counts.violations += bool(np.any(np.abs(wheels) > limit))
            reference_next = model.reference.pose((k + 1) * model.ts)

            def next_error(slip: np.ndarray, pose: np.ndarray = pose,
                           wheels: np.ndarray = wheels,
                           reference_next: np.ndarray = reference_next) -> np.ndarray:
                return tracking_error(robot.step(pose, wheels, model.ts, slip), reference_next)

            if adversary == "bang_bang" or (adversary == "greedy"
                                            and rng.random() < GREEDY_EXPLORATION):
                slip = corners[int(rng.integers(4))]
            else:
                options = corners if adversary == "greedy" else [
                    nominal_slip + rng.uniform(-delta, delta, 2) for _ in range(SEARCH_SAMPLES)]
                slip = max(options, key=lambda s: gauge(k + 1, next_error(s)))
            pose = robot.step(pose, wheels, model.ts, slip)
            e = tracking_error(pose, reference_next)
            counts.steps += 1
        counts.runs += 1
        if progress is not None:
            progress()
    counts.seconds = time.perf_counter() - tic
    return counts


SETTLED = np.array([0.02, 0.02, 0.05])  # m, m, rad: |e| within this counts as converged
SETTLED_UNDER_SLIP = np.array([0.05, 0.05, 0.15])  # the same under the interval's slip (one
# sample of slip +-0.02 turns the heading by up to 0.037 rad)


def settling_time(errors: np.ndarray, ts: float, box: np.ndarray = SETTLED) -> float:
    """The first time after which every error stays within ``box`` (inf if never)."""
    outside = np.any(np.abs(errors) > box, axis=1)
    if outside[-1]:
        return float("inf")
    last = np.flatnonzero(outside)
    return float((last[-1] + 1) * ts) if last.size else 0.0


def convergence(certificate: CircleCertificate, steps: int = 160, seeds: int = 20
                ) -> dict[str, dict[str, float]]:
    """Settling time (SETTLED under the nominal slip, SETTLED_UNDER_SLIP under bang-bang
    slip) from the certificate's e(0) on the paper's circle of the
    certified controller and of robust LMPC with the linear tube (the paper's scenario,
    rlmpc/scenarios/paper.toml), on the exact robot under the nominal slip and under the
    same bang-bang slip sequences in the certified interval (``seeds`` of them): the
    median and the worst over the sequences. Measure with::

        python -m rlmpc.studies.slip_attack --convergence
    """
    from importlib import resources

    from . import build
    from .experiment import build_controller
    from .scenario import load_scenario

    with resources.as_file(resources.files("rlmpc") / "scenarios" / "paper.toml") as path:
        scenario = load_scenario(path)
    problem = build.problem(scenario)
    lmpc = build_controller("robust_lmpc", problem, build.experiment_config(scenario))
    model, robot = problem.model, problem.model.robot
    delta = certificate.slip_spread

    def run(which: str, slips: np.ndarray, box: np.ndarray) -> float:
        e = certificate.initial_error.copy()
        pose = pose_from_error(model.reference.pose(0.0), e)
        if which == "linear_tube":
            lmpc.reset(e)
        errors = []
        for k in range(steps):
            if which == "linear_tube":
                wheels = lmpc.step(e).wheel_speeds
            else:
                wheels = model.feedforward + certificate.command(k, e)
            pose = robot.step(pose, wheels, model.ts, slips[k])
            e = tracking_error(pose, model.reference.pose((k + 1) * model.ts))
            errors.append(e)
        return settling_time(np.array(errors), model.ts, box)

    out: dict[str, dict[str, float]] = {}
    for which in ("certified", "linear_tube"):
        nominal = run(which, np.tile(robot.nominal_slip, (steps, 1)), SETTLED)
        times = [run(which, robot.nominal_slip + delta * np.random.default_rng(seed).choice(
            [-1.0, 1.0], size=(steps, 2)), SETTLED_UNDER_SLIP) for seed in range(seeds)]
        out[which] = {"nominal_slip": nominal, "bang_bang_median": float(np.median(times)),
                      "bang_bang_worst": float(np.max(times))}
    return out


def main(argv: list[str] | None = None) -> int:
    """Certify the paper's circle from its start and examples/figure_eight.toml from its
    start box at the given slip spreads, then attack each certificate; prints the counts."""
    import argparse
    from importlib import resources

    from ..model.problem import paper_problem
    from . import build
    from .scenario import load_scenario
    from .slip_certificate import PAPER_START, certify_circle, certify_periodic

    parser = argparse.ArgumentParser(prog="python -m rlmpc.studies.slip_attack")
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--circle-slip", type=float, default=0.02)
    parser.add_argument("--eight-slip", type=float, default=0.01)
    parser.add_argument("--eight-start", type=float, nargs=3, default=(0.02, 0.02, 0.05))
    parser.add_argument("--eight-runs", type=int, default=None)
    parser.add_argument("--only", choices=("circle", "eight"), default=None)
    parser.add_argument("--adversaries", nargs="+", choices=ADVERSARIES, default=ADVERSARIES)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frontier", action="store_true",
                        help="only the circle's largest slip interval per start box")
    parser.add_argument("--convergence", action="store_true",
                        help="only the settling times on the circle (convergence())")
    args = parser.parse_args(argv)
    if args.frontier:
        from .slip_certificate import start_frontier

        boxes = [(0.0, 0.0, 0.0), (0.01, 0.01, 0.02), (0.02, 0.02, 0.04), (0.04, 0.04, 0.08)]
        for box, found in start_frontier(paper_problem("zoh"), PAPER_START, boxes, 0.005,
                                         0.025):
            largest = found.certified.slip_spread if found.certified else None
            refused = found.refused[0] if found.refused else None
            seconds = sum(s for _, _, s in found.tried)
            print(f"start box +-{list(box)}: largest certified {largest}, smallest refused "
                  f"{refused} ({seconds:.0f} s)", flush=True)
        return 0
    if args.convergence:
        certificate = certify_circle(paper_problem("zoh"), args.circle_slip, PAPER_START)
        print(convergence(certificate))
        return 0
    if args.only != "eight":
        problem = paper_problem("zoh")
        certificate = certify_circle(problem, args.circle_slip, PAPER_START)
        print(f"circle: certified slip +-{args.circle_slip:g} from {list(PAPER_START)} in "
              f"{certificate.seconds:.1f} s (handoff at sample {certificate.handoff})",
              flush=True)
        for adversary in args.adversaries:
            counts = attack(problem, certificate, adversary, args.runs, 160, args.seed)
            print(f"  {adversary}: {counts}", flush=True)
    if args.only != "circle":
        with resources.as_file(resources.files("rlmpc") / "scenarios"
                               / "figure_eight.toml") as path:
            problem = build.problem(load_scenario(path))
        certificate = certify_periodic(problem, args.eight_slip, args.eight_start)
        period = len(certificate.funnel.sets) - 1
        print(f"eight: certified slip +-{args.eight_slip:g} from +-{list(args.eight_start)} in "
              f"{certificate.seconds:.1f} s (period {period} samples)", flush=True)
        runs = args.runs if args.eight_runs is None else args.eight_runs
        for adversary in args.adversaries:
            counts = attack(problem, certificate, adversary, runs, period, args.seed)
            print(f"  {adversary}: {counts}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
