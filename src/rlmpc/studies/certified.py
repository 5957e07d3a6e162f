"""Runs of the certified nonlinear tube on the slipping robot, with adversarial slip.

At every sample the slip of each wheel is chosen within its interval
``[ibar - delta, ibar + delta]`` by an adversary:

- ``"bang_bang"``: each wheel at one end of its interval, drawn at random per sample;
- ``"greedy"``: of the four corner slips, the one that maximises the gauge of the next
  deviation ``e(k+1) - e_bar(k+1)`` in Z (the robot is stepped for each, exactly).

A run counts tube exits (a measured ``e - e_bar`` outside Z), constraint violations (e
outside E, a command the guard had to clip), QP failures (a solve not OPTIMAL) and
fallbacks (a plan not from an OPTIMAL solve).

Measure with::

    python -c "from rlmpc.studies.certified import campaign; print(campaign(1000))"
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from importlib import resources

import numpy as np

from ..control.controller import PlanSource, RobustLMPC
from ..control.lqr import LinearQuadraticRegulator
from ..control.nonlinear_tube import (
    CERTIFIED_REGION,
    CERTIFIED_SLIP_SPREAD,
    NonlinearTube,
    certified_circle_problem,
    design_nonlinear_tube,
)
from ..control.qp import QPStatus
from ..model.error_model import pose_from_error, tracking_error
from ..model.problem import TrackingProblem
from ..sets.remainder import RemainderRegion

__all__ = ["CampaignCounts", "campaign", "certified_controller", "run_adversarial"]


@dataclass
class CampaignCounts:
    runs: int = 0
    steps: int = 0
    exits: int = 0
    violations: int = 0
    qp_failures: int = 0
    fallbacks: int = 0
    max_gauge: float = 0.0
    cost: float = 0.0  # sum over the steps of e' Q e + u' R u (u the applied feedback)
    step_seconds: float = 0.0  # total time in controller.step


def certified_controller(native: bool | None = None
                         ) -> tuple[TrackingProblem, NonlinearTube, RobustLMPC]:
    """The shipped certified scenario's problem, tube and robust LMPC."""
    problem = certified_circle_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    region = RemainderRegion(*(np.array(part) for part in CERTIFIED_REGION))
    tube = design_nonlinear_tube(problem, lqr, region, CERTIFIED_SLIP_SPREAD, 15)
    return problem, tube, RobustLMPC(problem, tube=tube, native=native)


def run_adversarial(problem: TrackingProblem, tube: NonlinearTube | None,
                    controller: RobustLMPC, e0: np.ndarray, steps: int, mode: str,
                    rng: np.random.Generator, counts: CampaignCounts,
                    spread: np.ndarray | None = None) -> None:
    """One run from e0 (module docstring); adds to ``counts``. The slip interval is the
    certified tube's, or ``spread`` for a controller with the linear tube (``tube=None``);
    the gauge is of the controller's own Z."""
    model, robot = problem.model, problem.model.robot
    spread = tube.slip_spread if tube is not None else np.asarray(spread, dtype=np.float64)
    corners = [robot.nominal_slip + np.array(s) * spread
               for s in itertools.product((-1.0, 1.0), repeat=2)]
    low, high = problem.wheel_speed_bounds
    membership = controller.tube.z
    pose = pose_from_error(model.reference.pose(0.0), e0)
    e = e0.copy()
    controller.reset(e)
    for k in range(steps):
        gauge = float(membership.gauge(e - controller.nominal))
        counts.max_gauge = max(counts.max_gauge, gauge)
        counts.exits += gauge > 1.0 + 1e-9
        counts.violations += bool(np.any(np.abs(e) > problem.error_limit))
        start = time.perf_counter()
        step = controller.step(e)
        counts.step_seconds += time.perf_counter() - start
        counts.cost += float(e @ problem.q @ e + step.feedback @ problem.r @ step.feedback)
        counts.qp_failures += step.status is not QPStatus.OPTIMAL
        counts.fallbacks += step.source is not PlanSource.OPTIMAL
        counts.violations += bool(step.saturated or np.any(step.wheel_speeds < low)
                                  or np.any(step.wheel_speeds > high))
        reference_next = model.reference.pose((k + 1) * model.ts)
        if mode == "bang_bang":
            slip = corners[int(rng.integers(4))]
        else:
            nominal = controller.nominal
            gauges = [float(membership.gauge(tracking_error(
                robot.step(pose, step.wheel_speeds, model.ts, s), reference_next) - nominal))
                for s in corners]
            slip = corners[int(np.argmax(gauges))]
        pose = robot.step(pose, step.wheel_speeds, model.ts, slip)
        e = tracking_error(pose, reference_next)
        counts.steps += 1
    counts.runs += 1


def initial_errors(tube: NonlinearTube, count: int, rng: np.random.Generator) -> np.ndarray:
    """Errors drawn uniformly in the terminal set O_infinity (inside R_e), by rejection."""
    region = tube.region
    out: list[np.ndarray] = []
    while len(out) < count:
        e = rng.uniform(region.error_lower, region.error_upper)
        if tube.terminal.contains(e, tol=0.0):
            out.append(e)
    return np.array(out)


def campaign(runs: int = 1000, steps: int = 160, seed: int = 0,
             native: bool | None = None) -> dict[str, CampaignCounts]:
    """``runs`` runs per adversary (half bang-bang, half greedy when both are asked: here
    ``runs`` of each), one lap each, from errors in the terminal set."""
    problem, tube, controller = certified_controller(native)
    rng = np.random.default_rng(seed)
    result = {}
    for mode in ("bang_bang", "greedy"):
        counts = CampaignCounts()
        for e0 in initial_errors(tube, runs, rng):
            run_adversarial(problem, tube, controller, e0, steps, mode, rng, counts)
        result[mode] = counts
    return result


def comparison(runs: int = 200, steps: int = 160, seed: int = 0) -> dict[str, dict[str, object]]:
    """The shipped certified scenario (rlmpc/scenarios/certified_nonlinear.toml, the same as
    examples/certified_nonlinear.toml) with its robust
    LMPC on the linear tube (``[tube] model = "linear"``: D from the slip interval, the error
    model's certificate) and on the nonlinear one, run on the exact robot with both
    adversaries from the same initial errors (in the nonlinear tube's terminal set):
    Z's half-widths, the nominal boxes (E and U tightened), tracking cost per run, tube exits
    and the mean step time. Measure with::

        python -c "from rlmpc.studies.certified import comparison; print(comparison())"
    """
    from dataclasses import replace

    from .experiment import build_controller
    from .scenario import load_scenario

    with resources.as_file(resources.files("rlmpc") / "scenarios"
                           / "certified_nonlinear.toml") as path:  # shipped with the package
        nonlinear_scenario = load_scenario(path)
    problem = nonlinear_scenario.problem()
    out: dict[str, dict[str, object]] = {}
    rng = np.random.default_rng(seed)
    certified: NonlinearTube | None = None
    starts = None
    for model in ("nonlinear", "linear"):
        scenario = replace(nonlinear_scenario, tube_model=model)
        config = scenario.experiment_config()
        controller = build_controller("robust_lmpc", problem, config)
        assert isinstance(controller, RobustLMPC)
        if model == "nonlinear":
            certified = controller.certified  # type: ignore[attr-defined]
        tube = controller.tube
        if starts is None:
            assert certified is not None
            starts = initial_errors(certified, runs, rng)
        row: dict[str, object] = {
            "z_halfwidths": tube.z.halfwidths().tolist(),
            "error_bounds": tube.error_upper.tolist(),
            "feedback_bounds": [tube.feedback_lower[0].tolist(), tube.feedback_upper[0].tolist()]}
        for mode in ("bang_bang", "greedy"):
            counts = CampaignCounts()
            for e0 in starts[:runs]:
                run_adversarial(problem, None, controller, e0, steps, mode,
                                np.random.default_rng([seed, int(counts.runs)]), counts,
                                spread=np.array([config.slip_spread] * 2))
            row[mode] = counts
        out[model] = row
    return out
