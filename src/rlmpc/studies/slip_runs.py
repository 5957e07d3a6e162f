"""Runs of robust LMPC on the exact slipping robot with adversarial slip, the loop in C.

:func:`rlmpc.studies.certified.run_adversarial` is the reference: per sample the terminal
test of e_bar, the gauge of e - e_bar in Z, the error box, the controller's step, the cost
e' Q e + u' R u, the QP's status and the plan's source, the wheel box, then the slip (a
corner drawn beforehand, or of the corners (greedy) or of the sample's drawn candidates
(random search) the first that maximises the next deviation's gauge)
and the robot's exact arc (:meth:`rlmpc.model.robot.DifferentialDriveRobot.step`) with its
tracking error. :func:`run_slip` hands the same run to ``Controller.run_slip``
(``rlmpc/_native/loop/slip_run.c``): the same operations in the same order, the gauge by
the polar climb of :mod:`rlmpc.sets.gauge_table` (the maximum over every facet to 1e-13).
The random draws stay in Python: the bang-bang corners are drawn here, the same draws as
the reference's one ``rng.integers(4)`` per sample, so the same seed gives the same slip
sequence; the random search's candidates are drawn here too, the reference's 16
``rng.uniform(-delta, delta, 2)`` per sample taken in one bulk draw of the same doubles in
the same order.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import FloatArray
from ..control.qp import QPStatus
from ..control.robust import RobustLMPC
from ..control.step import PlanSource
from ..errors import ParameterError
from ..model.error_model import pose_from_error
from ..model.problem import TrackingProblem
from ..model.robot import DifferentialDriveRobot
from ..sets.robust_terminal import RobustTerminalSet

__all__ = ["ADVERSARIES", "GREEDY", "SEARCH", "SEARCH_SAMPLES", "SlipRun", "bang_bang_choices",
           "run_slip", "search_options", "slip_corners"]

ADVERSARIES = ("bang_bang", "greedy", "random_search")
GREEDY = -1  # a sample's choice that asks for the greedy corner
SEARCH = -2  # a sample's choice that asks for the worst of its drawn candidates
SEARCH_SAMPLES = 16  # candidate slips drawn per sample by the random search


@dataclass(frozen=True)
class SlipRun:
    """One run's records and counts (as :class:`rlmpc.studies.certified.CampaignCounts`)."""

    errors: FloatArray  # (steps + 1, 3): e(k), row 0 the start
    slips: FloatArray  # (steps, 2): the slip applied at each sample
    gauges: FloatArray  # (steps,): the gauge of e(k) - e_bar(k) in Z
    steps: int
    exits: int
    violations: int
    qp_failures: int
    fallbacks: int
    terminal_exits: int
    max_gauge: float  # the largest gauge, at least the max_gauge given
    cost: float
    step_seconds: float


def slip_corners(robot: DifferentialDriveRobot, spread: FloatArray) -> FloatArray:
    """The four corner slips ibar + s spread, s in {-1, 1}^2 in itertools.product's order."""
    return np.array([robot.nominal_slip + np.array(s) * spread
                     for s in itertools.product((-1.0, 1.0), repeat=2)])


def bang_bang_choices(rng: np.random.Generator, steps: int) -> NDArray[np.int32]:
    """The corners of a bang-bang run: the draws of one ``rng.integers(4)`` per sample, in
    order (NumPy's bounded 64-bit integers take the same draws one by one or in bulk, and
    leave the generator in the same state; tests/test_slip_runs.py checks both)."""
    return rng.integers(4, size=steps, dtype=np.int64).astype(np.int32)


def search_options(rng: np.random.Generator, steps: int, nominal_slip: FloatArray,
                   spread: FloatArray) -> tuple[NDArray[np.int32], FloatArray]:
    """A random-search run's choices (all ``SEARCH``) and candidates, steps x 16 x 2: slip
    ibar + u with u uniform in [-delta, delta]^2, the draws of the reference's 16
    ``rng.uniform(-spread, spread, 2)`` per sample in order (NumPy's uniform doubles are
    taken one by one in C order, in bulk or not; tests/test_certified_random.py checks it)."""
    spread = np.asarray(spread, dtype=np.float64)
    options = nominal_slip + rng.uniform(-spread, spread, size=(steps, SEARCH_SAMPLES, 2))
    return np.full(steps, SEARCH, dtype=np.int32), np.ascontiguousarray(options)


def run_slip(problem: TrackingProblem, controller: RobustLMPC, e0: FloatArray, steps: int,
             corners: FloatArray, choices: NDArray[np.int32], start: int = 0,
             terminal: RobustTerminalSet | None = None, max_gauge: float = 0.0,
             options: FloatArray | None = None) -> SlipRun | None:
    """``steps`` samples from e0 at sample ``start`` with the slip ``corners[choices[k]]``
    (``GREEDY``: the greedy corner; ``SEARCH``: the worst of ``options[k]``, steps x n x 2
    candidates), the whole loop in C; None where the controller's step does not run in C.
    ``terminal``: count the samples whose e_bar is outside O."""
    if not controller.native:
        return None
    choices = np.ascontiguousarray(choices, dtype=np.int32)
    if choices.shape != (steps,):
        raise ParameterError(f"choices must hold one entry per sample ({steps}), got shape "
                             f"{choices.shape}")
    options = (np.zeros((steps, 0, 2)) if options is None
               else np.ascontiguousarray(options, dtype=np.float64))
    if options.ndim != 3 or options.shape[0] != steps or options.shape[2] != 2:
        raise ParameterError(f"options must be steps x n x 2 ({steps} x n x 2), got shape "
                             f"{options.shape}")
    model, robot = problem.model, problem.model.robot
    ts = model.ts
    e = np.array(e0, dtype=np.float64)
    if model.time_varying:
        controller.reset(e, start=start)
    else:
        controller.reset(e)
    references = np.ascontiguousarray(model.reference.pose(ts * np.arange(start,
                                                                          start + steps + 1)))
    pose = np.ascontiguousarray(pose_from_error(model.reference.pose(start * ts), e))
    low, high = (np.broadcast_to(np.asarray(b, dtype=np.float64), (2,))
                 for b in problem.wheel_speed_bounds)
    bounds = np.concatenate([np.broadcast_to(problem.error_limit, (3,)), low, high])
    weights = np.concatenate([np.asarray(problem.q, dtype=np.float64).ravel(),
                              np.asarray(problem.r, dtype=np.float64).ravel()])
    z = controller.tube.z
    if terminal is None:
        normals, offsets = np.zeros((0, 3)), np.zeros(0)
    else:
        normals = np.ascontiguousarray(terminal.normals, dtype=np.float64)
        offsets = np.ascontiguousarray(terminal.offsets, dtype=np.float64)
    errors = np.empty((steps + 1, 3))
    errors[0] = e
    slips, gauges = np.empty((steps, 2)), np.empty(steps)
    counts, sums = np.zeros(6, dtype=np.int64), np.array([max_gauge, 0.0, 0.0])
    controller.run_slip(
        pose, references, steps, np.ascontiguousarray(corners, dtype=np.float64), choices,
        np.array([robot.wheel_radius, robot.track_width, ts]), bounds, weights,
        *z.gauge_table.arrays(), np.ascontiguousarray(z.center, dtype=np.float64), normals,
        offsets, int(QPStatus.OPTIMAL), int(PlanSource.OPTIMAL), errors, slips, gauges, counts,
        sums, options)
    return SlipRun(errors, slips, gauges, *(int(c) for c in counts), float(sums[0]),
                   float(sums[1]), float(sums[2]))
