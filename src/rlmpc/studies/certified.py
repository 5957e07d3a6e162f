"""Runs of the certified nonlinear tube on the slipping robot, with adversarial slip.

At every sample the slip of each wheel is chosen within its interval
``[ibar - delta, ibar + delta]`` by an adversary:

- ``"bang_bang"``: each wheel at one end of its interval, drawn at random per sample;
- ``"greedy"``: of the four corner slips, the one that maximises the gauge of the next
  deviation ``e(k+1) - e_bar(k+1)`` in Z (the robot is stepped for each, exactly);
- ``"random_search"``: per sample, ``SEARCH_SAMPLES`` (16) slips drawn uniformly in the
  box ``ibar + [-delta, delta]^2`` (one ``rng.uniform(-delta, delta, 2)`` each, in order),
  and of them the first that maximises the same gauge of ``e(k+1) - e_bar(k+1)`` in Z: a
  search of the box's interior, where the greedy adversary tries its corners only.

A run counts tube exits (a measured ``e - e_bar`` outside Z), constraint violations (e
outside E, a command the guard had to clip), QP failures (a solve not OPTIMAL) and
fallbacks (a plan not from an OPTIMAL solve); on the figure-eight also the steps whose
nominal e_bar left the terminal set O (``terminal_exits``, 0 by the theorem of
:mod:`rlmpc.control.nonlinear_tube`).

Measure with::

    python -c "from rlmpc.studies.certified import campaign; print(campaign(1000))"
    python -c "from rlmpc.studies.certified import eight_campaign; print(eight_campaign(1000, 200))"
    python -m rlmpc.bench.slip_campaigns   # each adversary's time, in C
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from importlib import resources

import numpy as np

from .. import limits
from .._checks import check_positive_int, show
from ..control.laguerre import LaguerreBasis
from ..control.lqr import LinearQuadraticRegulator
from ..control.nonlinear_tube import (
    CERTIFIED_REGION,
    CERTIFIED_SLIP_SPREAD,
    NonlinearEnvelopeTube,
    NonlinearTube,
    certified_circle_problem,
    design_nonlinear_tube,
)
from ..control.qp import QPStatus
from ..control.robust import RobustLMPC
from ..control.step import PlanSource
from ..errors import ParameterError
from ..model.error_model import pose_from_error, tracking_error
from ..model.problem import TrackingProblem
from ..sets.remainder import RemainderRegion
from ..sets.robust_terminal import RobustTerminalSet
from .progress import progress_bar, wants_progress
from .slip_runs import (
    ADVERSARIES,
    GREEDY,
    SEARCH_SAMPLES,
    SlipRun,
    bang_bang_choices,
    run_slip,
    search_options,
    slip_corners,
)

__all__ = [
    "CampaignCounts",
    "FeasibilityCounts",
    "campaign",
    "certified_controller",
    "certified_eight_controller",
    "eight_campaign",
    "eight_comparison",
    "eight_feasibility",
    "eight_starts",
    "run_adversarial",
    "run_adversarial_native",
]

EIGHT_SCENARIO = "certified_nonlinear_eight.toml"  # in rlmpc/scenarios, = the example file
EIGHT_LAP = 9_600  # samples of its lap (480 s at Ts = 0.05 s): the longest run on it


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
    terminal_exits: int = 0  # steps whose nominal e_bar was outside O (trajectory runs)


def certified_controller(native: bool | None = None
                         ) -> tuple[TrackingProblem, NonlinearTube, RobustLMPC]:
    """The shipped certified scenario's problem, tube and robust LMPC."""
    problem = certified_circle_problem()
    a, b = problem.model.matrices
    lqr = LinearQuadraticRegulator(a, b, problem.q, problem.r)
    region = RemainderRegion(*(np.array(part) for part in CERTIFIED_REGION))
    tube = design_nonlinear_tube(problem, lqr, region, CERTIFIED_SLIP_SPREAD, 15)
    return problem, tube, RobustLMPC(problem, tube=tube, native=native)


def run_adversarial(problem: TrackingProblem, tube: NonlinearTube | NonlinearEnvelopeTube | None,
                    controller: RobustLMPC, e0: np.ndarray, steps: int, mode: str,
                    rng: np.random.Generator, counts: CampaignCounts,
                    spread: np.ndarray | None = None, start: int = 0,
                    terminal: RobustTerminalSet | None = None,
                    trace: list[tuple[np.ndarray, np.ndarray, float]] | None = None) -> None:
    """One run from e0 (module docstring); adds to ``counts``. The slip interval is the
    certified tube's, or ``spread`` for a controller with the linear tube (``tube=None``);
    the gauge is of the controller's own Z. On a trajectory the run starts at sample
    ``start``; with ``terminal`` (O) it counts the steps whose nominal is outside O.
    ``trace`` gets (e(k), the slip applied, the gauge) of every sample."""
    model, robot = problem.model, problem.model.robot
    spread = tube.slip_spread if tube is not None else np.asarray(spread, dtype=np.float64)
    corners = [robot.nominal_slip + np.array(s) * spread
               for s in itertools.product((-1.0, 1.0), repeat=2)]
    low, high = problem.wheel_speed_bounds
    membership = controller.tube.z
    ts = model.ts
    pose = pose_from_error(model.reference.pose(start * ts), e0)
    e = e0.copy()
    if model.time_varying:
        controller.reset(e, start=start)
    else:
        controller.reset(e)
    for k in range(start, start + steps):
        if terminal is not None:
            counts.terminal_exits += not terminal.contains(controller.nominal, tol=0.0)
        gauge = float(membership.gauge(e - controller.nominal))
        counts.max_gauge = max(counts.max_gauge, gauge)
        counts.exits += gauge > 1.0 + 1e-9
        counts.violations += bool(np.any(np.abs(e) > problem.error_limit))
        tic = time.perf_counter()
        step = controller.step(e)
        counts.step_seconds += time.perf_counter() - tic
        counts.cost += float(e @ problem.q @ e + step.feedback @ problem.r @ step.feedback)
        counts.qp_failures += step.status is not QPStatus.OPTIMAL
        counts.fallbacks += step.source is not PlanSource.OPTIMAL
        counts.violations += bool(step.saturated or np.any(step.wheel_speeds < low)
                                  or np.any(step.wheel_speeds > high))
        reference_next = model.reference.pose((k + 1) * ts)
        if mode == "bang_bang":
            slip = corners[int(rng.integers(4))]
        else:  # the candidate whose e(k+1) - e_bar(k+1) has the largest gauge (the first)
            candidates = corners if mode == "greedy" else [
                robot.nominal_slip + rng.uniform(-spread, spread, 2)
                for _ in range(SEARCH_SAMPLES)]
            nominal = controller.nominal
            gauges = [float(membership.gauge(tracking_error(
                robot.step(pose, step.wheel_speeds, model.ts, s), reference_next) - nominal))
                for s in candidates]
            slip = candidates[int(np.argmax(gauges))]
        if trace is not None:
            trace.append((e, slip, gauge))
        pose = robot.step(pose, step.wheel_speeds, model.ts, slip)
        e = tracking_error(pose, reference_next)
        counts.steps += 1
    counts.runs += 1


def run_adversarial_native(problem: TrackingProblem,
                           tube: NonlinearTube | NonlinearEnvelopeTube | None,
                           controller: RobustLMPC, e0: np.ndarray, steps: int, mode: str,
                           rng: np.random.Generator, counts: CampaignCounts,
                           spread: np.ndarray | None = None, start: int = 0,
                           terminal: RobustTerminalSet | None = None) -> SlipRun | None:
    """:func:`run_adversarial` with the whole loop in C (:mod:`rlmpc.studies.slip_runs`):
    the same draws from ``rng``, slips, states and counts; None (nothing run, nothing drawn)
    where the controller's step does not run in C."""
    if mode not in ADVERSARIES:
        raise ParameterError(f"mode must be one of {', '.join(ADVERSARIES)}, got {show(mode)}")
    if not controller.native:
        return None
    spread = tube.slip_spread if tube is not None else np.asarray(spread, dtype=np.float64)
    robot = problem.model.robot
    options = None
    if mode == "bang_bang":
        choices = bang_bang_choices(rng, steps)
    elif mode == "greedy":
        choices = np.full(steps, GREEDY, dtype=np.int32)
    else:
        choices, options = search_options(rng, steps, robot.nominal_slip, spread)
    run = run_slip(problem, controller, e0, steps, slip_corners(robot, spread),
                   choices, start, terminal, counts.max_gauge, options)
    assert run is not None  # the step runs in C
    counts.runs += 1
    counts.steps += run.steps
    counts.exits += run.exits
    counts.violations += run.violations
    counts.qp_failures += run.qp_failures
    counts.fallbacks += run.fallbacks
    counts.terminal_exits += run.terminal_exits
    counts.max_gauge = run.max_gauge
    counts.cost += run.cost
    counts.step_seconds += run.step_seconds
    return run


def _run(problem: TrackingProblem, tube: NonlinearTube | NonlinearEnvelopeTube | None,
         controller: RobustLMPC, e0: np.ndarray, steps: int, mode: str,
         rng: np.random.Generator, counts: CampaignCounts, start: int = 0,
         terminal: RobustTerminalSet | None = None) -> None:
    """One run of a campaign: in C where the controller's step is, else in Python."""
    if run_adversarial_native(problem, tube, controller, e0, steps, mode, rng, counts,
                              start=start, terminal=terminal) is None:
        run_adversarial(problem, tube, controller, e0, steps, mode, rng, counts, start=start,
                        terminal=terminal)

def initial_errors(tube: NonlinearTube | NonlinearEnvelopeTube, count: int,
                   rng: np.random.Generator) -> np.ndarray:
    """Errors drawn uniformly in the terminal set O_infinity (inside R_e), by rejection."""
    terminal = tube.terminal
    if isinstance(terminal, RobustTerminalSet):  # from O's bounding box, much smaller than R
        low, high = -terminal.reach, terminal.reach
    else:
        low, high = tube.region.error_lower, tube.region.error_upper
    out: list[np.ndarray] = []
    while len(out) < count:
        e = rng.uniform(low, high)
        if terminal.contains(e, tol=0.0):
            out.append(e)
    return np.array(out)


def _campaign_arguments(runs: int, steps: int, seed: int, progress: bool | None,
                        lap: int | None = None) -> None:
    """The arguments of a campaign, checked before anything is designed."""
    check_positive_int(runs, "runs", limits.MAX_RUNS)
    check_positive_int(steps, "steps", limits.MAX_STEPS if lap is None else lap)  # no traces
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= limits.MAX_SEED:
        raise ParameterError(f"seed must be an integer in [0, 2**64 - 1], got {show(seed)}")
    wants_progress(progress)


def campaign(runs: int = 1000, steps: int = 160, seed: int = 0,
             native: bool | None = None, progress: bool | None = None
             ) -> dict[str, CampaignCounts]:
    """``runs`` runs per adversary (bang-bang, greedy, random search: ``runs`` of each), one
    lap each, from errors in the terminal set.

    ``progress``: a bar over the 3 ``runs`` runs on stderr (1000 laps of each adversary take
    minutes); by default (None) only when stderr is a terminal, False prints nothing."""
    _campaign_arguments(runs, steps, seed, progress)
    problem, tube, controller = certified_controller(native)
    rng = np.random.default_rng(seed)
    result = {}
    with progress_bar(len(ADVERSARIES) * runs, "run", "certified campaign", progress) as bar:
        for mode in ADVERSARIES:
            counts = CampaignCounts()
            bar.set_postfix_str(mode)
            for e0 in initial_errors(tube, runs, rng):
                _run(problem, tube, controller, e0, steps, mode, rng, counts)
                bar.update()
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

    from . import build
    from .experiment import build_controller
    from .scenario import load_scenario

    with resources.as_file(resources.files("rlmpc") / "scenarios"
                           / "certified_nonlinear.toml") as path:  # shipped with the package
        nonlinear_scenario = load_scenario(path)
    problem = build.problem(nonlinear_scenario)
    out: dict[str, dict[str, object]] = {}
    rng = np.random.default_rng(seed)
    certified: NonlinearTube | None = None
    starts = None
    for model in ("nonlinear", "linear"):
        scenario = replace(nonlinear_scenario, tube_model=model)
        config = build.experiment_config(scenario)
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


# --- on the figure-eight: the certified envelope tube with its terminal set O ----------------


def _eight_scenario():  # type: ignore[no-untyped-def]
    from .scenario import load_scenario

    with resources.as_file(resources.files("rlmpc") / "scenarios" / EIGHT_SCENARIO) as path:
        return load_scenario(path)  # shipped with the package, = the example file


def certified_eight_controller(native: bool | None = None
                               ) -> tuple[TrackingProblem, NonlinearEnvelopeTube, RobustLMPC]:
    """examples/certified_nonlinear_eight.toml's problem, certified envelope tube and robust
    LMPC (O's rows on e_bar_1, nominal boxes R_e and R_u)."""
    from . import build
    from .experiment import design_certified_tube

    scenario = _eight_scenario()
    problem, config = build.problem(scenario), build.experiment_config(scenario)
    tube = design_certified_tube(problem, config)
    assert isinstance(tube, NonlinearEnvelopeTube)  # a trajectory's
    basis = LaguerreBasis(config.pole, config.orders, config.horizon)
    return problem, tube, RobustLMPC(problem, basis, tube=tube, native=native)


def eight_starts(problem: TrackingProblem, runs: int, steps: int) -> np.ndarray:
    """``runs`` start samples spread evenly over the lap, each with ``steps`` samples left."""
    windows = int(problem.model.reference.steps)  # type: ignore[attr-defined]
    return np.linspace(0, windows - steps, runs).round().astype(int)


def eight_campaign(runs: int = 1000, steps: int = 200, seed: int = 0,
                   native: bool | None = None, progress: bool | None = None
                   ) -> dict[str, CampaignCounts]:
    """``runs`` runs of ``steps`` samples per adversary on the exact robot along the eight,
    starting at samples spread over the whole lap (:func:`eight_starts`), from e(0) = e_bar(0)
    drawn uniformly in O; ``steps`` = the lap (9,600) runs whole laps from sample 0.

    ``progress``: as :func:`campaign`'s."""
    _campaign_arguments(runs, steps, seed, progress, EIGHT_LAP)
    problem, tube, controller = certified_eight_controller(native)
    rng = np.random.default_rng(seed)
    starts = eight_starts(problem, runs, steps)
    result = {}
    with progress_bar(len(ADVERSARIES) * runs, "run", "certified eight campaign",
                      progress) as bar:
        for mode in ADVERSARIES:
            counts = CampaignCounts()
            bar.set_postfix_str(mode)
            for e0, start in zip(initial_errors(tube, runs, rng), starts, strict=True):
                _run(problem, tube, controller, e0, steps, mode, rng, counts,
                     start=int(start), terminal=tube.terminal)
                bar.update()
            result[mode] = counts
    return result


def eight_comparison(runs: int = 200, steps: int = 200, seed: int = 0
                     ) -> dict[str, dict[str, object]]:
    """The certified eight (rlmpc/scenarios/certified_nonlinear_eight.toml) with its robust
    LMPC on the linear tube (``[tube] model = "linear"``: D from the slip interval, the
    envelope tube of the error model) and on the certified nonlinear one, on the exact robot
    with both adversaries, from the same starts (samples spread over the lap, errors in O):
    Z's half-widths, the nominal boxes, tracking cost, tube exits and step time."""
    from dataclasses import replace

    from . import build
    from .experiment import build_controller

    base = _eight_scenario()
    problem = build.problem(base)
    rng = np.random.default_rng(seed)
    out: dict[str, dict[str, object]] = {}
    starts = eight_starts(problem, runs, steps)
    errors = None
    for model in ("nonlinear", "linear"):
        scenario = replace(base, tube_model=model)
        config = build.experiment_config(scenario)
        controller = build_controller("robust_lmpc", problem, config)
        assert isinstance(controller, RobustLMPC)
        tube = controller.tube
        certified = getattr(controller, "certified", None)
        if errors is None:
            assert isinstance(certified, NonlinearEnvelopeTube)
            errors = initial_errors(certified, runs, rng)
        lower, upper = controller.planner.qp.source.input_boxes()  # type: ignore[attr-defined]
        row: dict[str, object] = {
            "z_halfwidths": tube.z.halfwidths().tolist(),
            "error_bounds": tube.error_upper.tolist(),
            "feedback_bounds": [lower.max(axis=0).tolist(), upper.min(axis=0).tolist()],
            "qp_rows": int(controller.qp.lower.size)}
        for mode in ("bang_bang", "greedy"):
            counts = CampaignCounts()
            for e0, start in zip(errors, starts, strict=True):
                run_adversarial(problem, None, controller, e0, steps, mode,
                                np.random.default_rng([seed, int(counts.runs)]), counts,
                                spread=np.array([config.slip_spread] * 2), start=int(start))
            row[mode] = counts
        out[model] = row
    return out


@dataclass
class FeasibilityCounts:
    """:func:`eight_feasibility`: QP solves from nominal errors in O over windows of the lap."""

    windows: int = 0
    points: int = 0  # (window, e_bar) pairs tested
    infeasible: int = 0  # the QP with O's rows was not solved to optimality there
    emergency_outside: int = 0  # u_bar = K e_bar took e_bar+ = A_K(k) e_bar out of O
    emergency_saturated: int = 0  # K e_bar left the sample's certified input box


def eight_feasibility(controller: RobustLMPC, tube: NonlinearEnvelopeTube, windows: int = 100,
                      sampled: int = 20, seed: int = 0) -> FeasibilityCounts:
    """How often the certified QP (with O's rows on e_bar_1) is infeasible from e_bar in O:
    at ``windows`` samples spread over the lap, from O's vertices and ``sampled`` points drawn
    in O; and, at the same points, whether the emergency law u_bar = K e_bar keeps
    e_bar+ = (A(k) + B(k) K) e_bar in O inside the certified input box (the step that covers
    an infeasible QP). Measure with::

        python -c "from rlmpc.studies.certified import *; p, t, c = certified_eight_controller(); print(eight_feasibility(c, t, 400, 40))"
    """
    samples = controller.trajectory_samples
    assert samples is not None  # a trajectory controller
    follower = controller.planner
    qp = follower.qp
    gain = controller.lqr.k
    terminal = tube.terminal
    rng = np.random.default_rng(seed)
    points = np.vstack([terminal.vertices, initial_errors(tube, sampled, rng)])
    counts = FeasibilityCounts()
    for k in np.linspace(0, samples.windows - 1, windows).round().astype(int):
        qp.select(int(k))  # type: ignore[attr-defined]
        a, b = samples.model_at(int(k))
        closed = a + b @ gain
        low, high = follower.emergency_box(int(k))
        for e in points:
            counts.points += 1
            counts.infeasible += qp.solve(e).status is not QPStatus.OPTIMAL
            counts.emergency_outside += not terminal.contains(closed @ e, tol=0.0)
            u = gain @ e
            rounding = 1e-12 * float(np.max(np.abs(np.concatenate([low, high]))))
            counts.emergency_saturated += bool(np.any(u < low - rounding)
                                               or np.any(u > high + rounding))
        counts.windows += 1
    return counts
