"""Closed-loop simulation and its per-step record.

A run applies ``controller.step`` to the measured error for ``steps`` samples. Only the
controller step is timed. Tube membership and constraint violations are evaluated after
the run on the recorded arrays (they are measurements, not part of the controller).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ._checks import FloatArray
from .controller import ControlStep
from .problem import TrackingProblem
from .zonotope import Zonotope

__all__ = ["ClosedLoopResult", "simulate"]

CONSTRAINT_TOLERANCE = 1e-9  # absolute slack when counting violations (m, rad, rad/s)
TUBE_TOLERANCE = 1e-9  # relative slack on the tube gauge when counting exits


class Controller(Protocol):
    @property
    def robust(self) -> bool: ...

    def reset(self, error: ArrayLike) -> None: ...

    def step(self, error: ArrayLike) -> ControlStep: ...


class Plant(Protocol):
    @property
    def pose(self) -> FloatArray: ...

    @property
    def error(self) -> FloatArray: ...

    def reset(self, initial_error: ArrayLike) -> FloatArray: ...

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Per-step record of one closed-loop run of N steps.

    Arrays indexed by sample k = 0..N have N + 1 rows; per-step arrays have N rows.

    Attributes:
        time: t_k, s (N + 1).
        pose: robot pose [x, y, theta] (N + 1, 3).
        reference: reference pose (N + 1, 3).
        error: measured error e_k (N + 1, 3).
        nominal: nominal error e_bar_k (N + 1, 3): the controller's own for robust
            controllers, else the disturbance-free run of the same controller, if given.
        feedback: u_k (N, 2); nominal_feedback: u_bar_k (N, 2); wheel_speeds: w_k (N, 2).
        status: QPStatus per step (N,); source: PlanSource per step (N,).
        iterations: QP iterations (N,); solve_time: time inside DAQP, s (N,).
        step_time: wall time of controller.step, s (N,).
        tube_gauge: the smallest lambda with e_k - e_bar_k in c + lambda (Z - c), c the
            centre of Z (N + 1,), if a tube was given: <= 1 inside the tube, and how far
            outside it the error went otherwise.
        state_violation: max_j(|e_j| - limit_j), clipped at 0 (N + 1,).
        input_violation: distance of w_k outside the wheel bounds (N,).
    """

    time: FloatArray
    pose: FloatArray
    reference: FloatArray
    error: FloatArray
    nominal: FloatArray | None
    feedback: FloatArray
    nominal_feedback: FloatArray
    wheel_speeds: FloatArray
    status: np.ndarray
    source: np.ndarray
    iterations: np.ndarray
    solve_time: FloatArray
    step_time: FloatArray
    tube_gauge: FloatArray | None
    state_violation: FloatArray
    input_violation: FloatArray

    @property
    def steps(self) -> int:
        return self.step_time.size

    @property
    def violations(self) -> int:
        """Samples with a state or input constraint violated beyond the tolerance."""
        return int(np.sum(self.state_violation[1:] > CONSTRAINT_TOLERANCE)
                   + np.sum(self.input_violation > CONSTRAINT_TOLERANCE))

    @property
    def in_tube(self) -> np.ndarray | None:
        """e_k - e_bar_k in Z, per sample (relative tolerance 1e-9), if a tube was given."""
        return None if self.tube_gauge is None else self.tube_gauge <= 1.0 + TUBE_TOLERANCE

    @property
    def tube_exits(self) -> int:
        """Samples with e - e_bar outside Z (0 when no tube was given)."""
        inside = self.in_tube
        return 0 if inside is None else int(np.sum(~inside))

    @property
    def max_tube_gauge(self) -> float | None:
        """Worst excursion: max_k of the tube gauge (<= 1 when the run never left the tube)."""
        return None if self.tube_gauge is None else float(np.max(self.tube_gauge))

    @property
    def qp_failures(self) -> int:
        """Steps whose QP was not solved to optimality."""
        return int(np.sum(self.status != 0))

    @property
    def fallbacks(self) -> int:
        """Steps that applied the shifted plan or the emergency law."""
        return int(np.sum(self.source != 0))


def simulate(
    controller: Controller,
    plant: Plant,
    problem: TrackingProblem,
    initial_error: ArrayLike,
    steps: int,
    tube: tuple[Zonotope, tuple[FloatArray, FloatArray]] | None = None,
    nominal: FloatArray | None = None,
    progress: Callable[[int], None] | None = None,
) -> ClosedLoopResult:
    """Run ``steps`` samples of ``controller`` on ``plant`` from ``initial_error``.

    ``tube`` is (Z, Z.facets()); with it, ``tube_gauge`` records where e - e_bar lies
    relative to Z, e_bar being the controller's nominal state (robust) or ``nominal``
    (an (N+1, 3) array).
    """
    reference = problem.model.reference
    ts = problem.model.ts
    times = ts * np.arange(steps + 1, dtype=np.float64)
    errors = np.empty((steps + 1, 3))
    poses = np.empty((steps + 1, 3))
    nominals = np.empty((steps + 1, 3))
    feedback = np.empty((steps, 2))
    nominal_feedback = np.empty((steps, 2))
    wheels = np.empty((steps, 2))
    status = np.empty(steps, dtype=np.int8)
    source = np.empty(steps, dtype=np.int8)
    iterations = np.empty(steps, dtype=np.int32)
    solve_time = np.empty(steps)
    step_time = np.empty(steps)
    robust = controller.robust

    e = plant.reset(initial_error)
    controller.reset(e)
    clock = time.perf_counter
    for k in range(steps):
        errors[k], poses[k] = e, plant.pose
        if robust:
            nominals[k] = controller.nominal  # type: ignore[attr-defined]
        start = clock()
        command = controller.step(e)
        step_time[k] = clock() - start
        wheels[k], feedback[k], nominal_feedback[k] = (
            command.wheel_speeds, command.feedback, command.nominal_feedback)
        status[k], source[k] = command.status, command.source
        iterations[k], solve_time[k] = command.iterations, command.solve_time
        e = plant.step(k, command.wheel_speeds)
        if progress is not None:
            progress(k)
    errors[steps], poses[steps] = e, plant.pose
    if robust:
        nominals[steps] = controller.nominal  # type: ignore[attr-defined]
    nominal_record = nominals if robust else nominal

    gauge = None
    if tube is not None and nominal_record is not None:
        gauge = tube[0].gauge(errors - nominal_record, tube[1])
    low, high = problem.wheel_speed_bounds
    return ClosedLoopResult(
        time=times,
        pose=poses,
        reference=np.array([reference.pose(t) for t in times]),
        error=errors,
        nominal=nominal_record,
        feedback=feedback,
        nominal_feedback=nominal_feedback,
        wheel_speeds=wheels,
        status=status,
        source=source,
        iterations=iterations,
        solve_time=solve_time,
        step_time=step_time,
        tube_gauge=gauge,
        state_violation=np.maximum(np.max(np.abs(errors) - problem.error_limit, axis=1), 0.0),
        input_violation=np.maximum(np.max(np.maximum(wheels - high, low - wheels), axis=1), 0.0),
    )
