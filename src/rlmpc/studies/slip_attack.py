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

    python -m rlmpc.studies.slip_attack            # the attacks in C (attack_native)
    python -m rlmpc.studies.slip_attack --python   # the Python reference (attack)
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..model.error_model import ErrorModel, pose_from_error, tracking_error
from ..model.problem import TrackingProblem
from ..sets.zonotope import Zonotope
from .slip_certificate import CircleCertificate, PeriodicCertificate

try:
    from .._native.funnel import attack as _attack_in_c
except ImportError:  # pragma: no cover - depends on the build
    _attack_in_c = None

__all__ = ["ADVERSARIES", "NATIVE", "AttackCounts", "attack", "attack_native", "convergence",
           "settling_time"]

NATIVE = _attack_in_c is not None
_POINT_TUBE = Zonotope(np.zeros(3), np.eye(3))  # a table the C loop reads when none climbs

ADVERSARIES = ("bang_bang", "greedy", "random_search")
SEARCH_SAMPLES = 16  # slips tried per sample by the random search
CLIMB_DIRECTIONS = 4096  # from this many directions a tube's gauge climbs its polar graph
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
           trace: list[tuple[np.ndarray, np.ndarray, float]] | None = None,
           controller: Any = None,
           progress: Callable[[], object] | None = None) -> AttackCounts:
    """``runs`` runs of ``steps`` samples (module docstring), at sample 0 from e(0) in the
    certificate's start set e_bar(0) + Z_0: its vertices first, then drawn uniformly (one
    point when Z_0 = {0}). ``trace`` gets (e(k), the slip applied, the gauge) of every
    sample of every run. :func:`attack_native` runs the same in C."""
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
            if trace is not None:
                trace.append((e, slip, g))
            pose = robot.step(pose, wheels, model.ts, slip)
            e = tracking_error(pose, reference_next)
            counts.steps += 1
        counts.runs += 1
        if progress is not None:
            progress()
    counts.seconds = time.perf_counter() - tic
    return counts


def attack_native(problem: TrackingProblem,
                  certificate: CircleCertificate | PeriodicCertificate, adversary: str,
                  runs: int, steps: int, seed: int = 0,
                  trace: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
                  ) -> AttackCounts | None:
    """:func:`attack` with the robot, the law, the gauges and the adversaries in C
    (``rlmpc/_native/loop/funnel_run.c``); None without the C module. The random draws are
    Python's, taken in the reference's order (a run's start, then per sample: a corner for
    bang-bang; a number in [0, 1) and, when it explores, a corner for greedy; 16 uniform
    slips for the random search), so a seed gives the same slips, states and counts.
    ``trace`` gets (errors, slips, gauges) of every run."""
    if adversary not in ADVERSARIES:
        raise ParameterError(f"adversary must be one of {', '.join(ADVERSARIES)}, got "
                             f"{adversary!r}")
    if _attack_in_c is None:
        return None
    tic = time.perf_counter()
    model, robot = problem.model, problem.model.robot
    rng = np.random.default_rng(seed)
    delta = certificate.slip_spread
    nominal_slip = robot.nominal_slip
    corners = np.array([nominal_slip + delta * np.array(s)
                        for s in itertools.product((-1.0, 1.0), repeat=2)])
    if isinstance(certificate, PeriodicCertificate) and steps > len(certificate.funnel.sets) - 1:
        raise ParameterError(f"steps must be at most the period "
                             f"({len(certificate.funnel.sets) - 1}), got {steps}")
    law = _affine_law(model, certificate, steps)
    tubes = _tube_table(certificate, steps)
    start_centre, start_set = certificate.tube(0)
    corner_starts = [start_centre + start_set.center + start_set.generators @ np.array(s)
                     for s in itertools.product((-1.0, 1.0), repeat=start_set.order)]
    references = np.ascontiguousarray(model.reference.pose(model.ts * np.arange(steps + 1)))
    limits = np.append(np.broadcast_to(problem.error_limit, (3,)),
                       float(problem.wheel_speed_bounds[1]))
    robot_row = np.array([robot.wheel_radius, robot.track_width, model.ts])
    counts = AttackCounts()
    tally, worst = np.zeros(3, dtype=np.int64), np.zeros(1)
    for run in range(runs):
        if run < len(corner_starts):
            e = corner_starts[run].copy()
        else:
            e = start_centre + start_set.sample(rng, 1, False)[0]
        choices, options = _draws(adversary, rng, steps, delta, nominal_slip)
        errors = np.empty((steps + 1, 3))
        errors[0] = e
        slips, gauges = np.empty((steps, 2)), np.empty(steps)
        pose = np.ascontiguousarray(pose_from_error(model.reference.pose(0.0), e))
        _attack_in_c(pose, references, steps, corners, choices, options, robot_row, limits,
                     *law, *tubes, errors, slips, gauges, tally, worst)
        if trace is not None:
            trace.append((errors, slips, gauges))
        counts.runs += 1
    counts.steps, counts.exits, counts.violations = (int(c) for c in tally)
    counts.max_gauge = float(worst[0])
    counts.seconds = time.perf_counter() - tic
    return counts


def _draws(adversary: str, rng: np.random.Generator, steps: int, delta: float,
           nominal_slip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One run's choices (a corner, -1 greedy, -2 the best option) and options, from
    ``rng`` in the order :func:`attack` draws them."""
    options = np.zeros((steps, 0, 2))
    if adversary == "bang_bang":  # one integers(4) a sample: the same draws in bulk
        choices = rng.integers(4, size=steps, dtype=np.int64).astype(np.int32)
    elif adversary == "greedy":
        choices = np.full(steps, -1, dtype=np.int32)
        for k in range(steps):
            if rng.random() < GREEDY_EXPLORATION:
                choices[k] = int(rng.integers(4))
    else:  # 16 uniform(-delta, delta, 2) a sample: the same draws in bulk
        choices = np.full(steps, -2, dtype=np.int32)
        options = nominal_slip + rng.uniform(-delta, delta, size=(steps, SEARCH_SAMPLES, 2))
    return choices, np.ascontiguousarray(options)


def _affine_law(model: ErrorModel, certificate: CircleCertificate | PeriodicCertificate,
                steps: int) -> tuple[np.ndarray, ...]:
    """(K, w_ff(k), u_bar(k), e_bar(k)) over the run: w = w_ff + u_bar + K (e - e_bar), with
    u_bar = e_bar = 0 where the law is K e (0 + K (e - 0) is K e exactly)."""
    gain = np.ascontiguousarray(certificate.gain, dtype=np.float64)
    inputs, nominal = np.zeros((steps, 2)), np.zeros((steps, 3))
    if isinstance(certificate, CircleCertificate):
        feedforward = np.tile(model.feedforward, (steps, 1))
        held = min(steps, certificate.handoff)
        inputs[:held] = certificate.nominal_inputs[:held]
        nominal[:held] = certificate.nominal[:held]
    else:
        feedforward = np.array([model.feedforward_along(k, 1)[0] for k in range(steps)])
    return gain, np.ascontiguousarray(feedforward, dtype=np.float64), inputs, nominal


def _tube_table(certificate: CircleCertificate | PeriodicCertificate,
                steps: int) -> tuple[np.ndarray, ...]:
    """(e_bar_t(k), set of each sample, the sets' direction offsets, their directions, their
    centres, the climbed set, its gauge table) for samples 0 .. steps: each distinct Z_k
    once, with f / ||G^T f||_1 for one facet of each pair (none for a point); the largest set
    climbs its polar graph (:mod:`rlmpc.sets.gauge_table`) from CLIMB_DIRECTIONS on."""
    centres, set_of, sets = [], [], {}
    for k in range(steps + 1):
        centre, z = certificate.tube(k)
        centres.append(centre)
        set_of.append(sets.setdefault(id(z), (len(sets), z))[0])
    ordered = [z for _, z in sorted(sets.values(), key=lambda item: item[0])]
    blocks = [z.half_gauge_directions.T if z.order else np.zeros((0, 3)) for z in ordered]
    offsets = np.concatenate([[0], np.cumsum([b.shape[0] for b in blocks])]).astype(np.int64)
    largest = int(np.argmax([b.shape[0] for b in blocks]))
    climbed = largest if blocks[largest].shape[0] >= CLIMB_DIRECTIONS else -1
    table = (ordered[largest] if climbed >= 0 else _POINT_TUBE).gauge_table
    return (np.ascontiguousarray(centres, dtype=np.float64), np.array(set_of, dtype=np.int64),
            offsets, np.ascontiguousarray(np.vstack(blocks)),
            np.ascontiguousarray([z.center for z in ordered], dtype=np.float64), climbed,
            *table.arrays())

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
    parser.add_argument("--python", action="store_true",
                        help="attack with the Python loop (the reference), not the C one")
    parser.add_argument("--convergence", action="store_true",
                        help="only the settling times on the circle (convergence())")
    args = parser.parse_args(argv)

    def run(*arguments: object) -> AttackCounts | None:
        """The attack in C unless --python (or without the C module)."""
        counts = None if args.python else attack_native(*arguments)  # type: ignore[arg-type]
        return attack(*arguments) if counts is None else counts  # type: ignore[arg-type]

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
            counts = run(problem, certificate, adversary, args.runs, 160, args.seed)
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
            counts = run(problem, certificate, adversary, runs, period, args.seed)
            print(f"  {adversary}: {counts}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
