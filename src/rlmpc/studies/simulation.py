"""Closed-loop simulation and its per-step record.

A run applies ``controller.step`` to the measured error for ``steps`` samples. Only the
controller step is timed. The controller sees what ``plant.step`` returns (the measurement,
which a plant may corrupt with noise); the record holds ``plant.error``, the true error. Tube membership and constraint violations are evaluated after
the run on the recorded arrays (they are measurements, not part of the controller).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from .. import limits
from .._checks import FloatArray, show
from ..control.controller import LinearRun
from ..control.step import ControlStep, PlanSource
from ..errors import ParameterError
from ..model.error_model import pose_from_error
from ..model.plant import LinearPlant
from ..model.problem import TrackingProblem
from ..sets.zonotope import Zonotope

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
        saturated: the command guard clipped w_k (N,), bool.
        recovered: the controller re-anchored its nominal state at step k (N,), bool.
        slip_estimate: the controller's slip estimate [i_l, i_r] used at step k (N, 2), if
            it estimates slip.
        plant_slip: the plant's actual slip during step k (N, 2), if the plant knows it (a
            physics plant reports the slip it measured).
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
    saturated: np.ndarray | None = None
    recovered: np.ndarray | None = None
    slip_estimate: FloatArray | None = None
    plant_slip: FloatArray | None = None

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
        """Steps that applied the shifted plan, the relaxed plan or the emergency law (not
        the optimal plan, nor the certified funnel law, which has no QP to fall back from)."""
        return int(np.sum((self.source != 0) & (self.source != PlanSource.CERTIFIED)))

    @property
    def saturated_samples(self) -> int:
        """Steps whose command the guard had to clip into the wheel limits."""
        return 0 if self.saturated is None else int(np.sum(self.saturated))

    @property
    def recoveries(self) -> int:
        """Steps at which the nominal state was re-anchored (e - e_bar had left Z)."""
        return 0 if self.recovered is None else int(np.sum(self.recovered))

    @property
    def max_wheel_speed(self) -> float:
        """max_k max(|w_l|, |w_r|), rad/s (0 for a run of no steps)."""
        return float(np.max(np.abs(self.wheel_speeds))) if self.wheel_speeds.size else 0.0

    def slip_figures(self) -> dict[str, FloatArray]:
        """Per wheel, NaN where unknown: ``plant_slip_mean`` (the plant's slip, NaN samples
        left out), ``slip_estimate_final``, and ``slip_estimate_final_error`` and
        ``slip_estimate_rms_error`` of slip_estimate - plant_slip (the final error at the
        last sample where both are known)."""
        unknown = np.full(2, np.nan)
        out = {"plant_slip_mean": unknown, "slip_estimate_final": unknown,
               "slip_estimate_final_error": unknown, "slip_estimate_rms_error": unknown}
        plant, estimate = self.plant_slip, self.slip_estimate
        if plant is not None and plant.size and np.isfinite(plant).any():
            with np.errstate(invalid="ignore"):  # an all-NaN wheel stays NaN
                out["plant_slip_mean"] = np.array(
                    [np.mean(column[np.isfinite(column)]) if np.isfinite(column).any()
                     else np.nan for column in plant.T])
        if estimate is None or not estimate.size:
            return out
        out["slip_estimate_final"] = estimate[-1]
        if plant is not None and plant.size:
            difference = estimate - plant
            finite = np.isfinite(difference)
            out["slip_estimate_rms_error"] = np.sqrt(np.array(
                [np.mean(difference[finite[:, i], i] ** 2) if finite[:, i].any() else np.nan
                 for i in range(2)]))
            rows = np.flatnonzero(finite.all(axis=1))
            if rows.size:
                out["slip_estimate_final_error"] = difference[rows[-1]]
        return out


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
    if (isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0
            or steps > limits.MAX_STEPS):
        raise ParameterError(f"steps must be an integer in [0, {limits.MAX_STEPS:,}] "
                             f"(rlmpc.limits), got {show(steps)}")
    capacity = getattr(plant, "capacity", None)
    if capacity is not None and steps > capacity:
        raise ParameterError(
            f"simulate asks for {steps} steps but the plant holds a disturbance or slip "
            f"sequence of {capacity}; draw one as long as the run")
    times = problem.model.ts * np.arange(steps + 1, dtype=np.float64)
    robust = controller.robust
    derived_pose = getattr(plant, "derived_pose", False)

    # Invariant: plant.step returns a new array each step and the controller does not
    # mutate its argument, so the loop can keep references instead of copies.
    e = plant.reset(initial_error)
    controller.reset(e)
    errors, commands, step_times = [plant.error], [], []
    nominal_list = [controller.nominal] if robust else []  # type: ignore[attr-defined]
    pose_list = [] if derived_pose else [plant.pose]
    estimates: list[FloatArray] | None = [] if hasattr(controller, "slip_estimate") else None
    clock = time.perf_counter
    step, advance = controller.step, plant.step
    run = None
    if (isinstance(plant, LinearPlant) and progress is None and estimates is None
            and steps > 0 and hasattr(controller, "run_linear")):
        run = controller.run_linear(*plant.affine_steps(steps), e, steps)  # type: ignore[attr-defined]
    if run is not None:  # the whole loop in C: the same commands and records
        plant.ran(steps, run.errors[-1])
        return _result(problem, times, steps, run.errors, run.nominal if robust else nominal,
                       _columns_of(run), run.step_time, tube, plant, None)
    for k in range(steps):
        start = clock()
        command = step(e)
        step_times.append(clock() - start)
        commands.append(command)
        if estimates is not None:
            estimates.append(controller.slip_estimate)  # type: ignore[attr-defined]
        e = advance(k, command.wheel_speeds)
        errors.append(plant.error)
        if robust:
            nominal_list.append(controller.nominal)  # type: ignore[attr-defined]
        if not derived_pose:
            pose_list.append(plant.pose)
        if progress is not None:
            progress(k)

    error_record = np.array(errors)
    poses = None if derived_pose else np.array(pose_list)
    columns = tuple(np.array(column) for column in zip(*commands, strict=True)) if commands else (
        np.empty((0, 2)), np.empty((0, 2)), np.empty((0, 2)), np.empty(0), np.empty(0),
        np.empty(0), np.empty(0), np.empty(0, bool), np.empty(0, bool))
    return _result(problem, times, steps, error_record,
                   np.array(nominal_list) if robust else nominal, columns,
                   np.array(step_times), tube, plant, estimates, poses)


def _columns_of(run: LinearRun) -> tuple[np.ndarray, ...]:
    """The per-step columns of a closed loop run in C, as :func:`simulate` records them."""
    outputs, codes = run.outputs, run.codes
    feedback = outputs[:, 2:4]
    nominal_feedback = outputs[:, 4:6] if outputs.shape[1] > 4 else feedback
    return (outputs[:, :2], feedback, nominal_feedback, codes[:, 0], codes[:, 1], codes[:, 2],
            run.solve_time, codes[:, 3].astype(bool), codes[:, 4].astype(bool))


def _result(problem: TrackingProblem, times: FloatArray, steps: int, error_record: FloatArray,
            nominal_record: FloatArray | None, columns: tuple[np.ndarray, ...],
            step_time: FloatArray, tube: tuple[Zonotope, tuple[FloatArray, FloatArray]] | None,
            plant: Plant, estimates: list[FloatArray] | None,
            poses: FloatArray | None = None) -> ClosedLoopResult:
    """The record of a closed loop (:func:`simulate`); ``poses`` None: derived from the
    errors and the reference."""
    reference_record = problem.model.reference.pose(times)
    if poses is None:
        poses = pose_from_error(reference_record, error_record)
    (wheels, feedback, nominal_feedback, status, source, iterations, solve_time, saturated,
     recovered) = columns
    plant_slip = getattr(plant, "slip_record", None)
    gauge = None
    if tube is not None and nominal_record is not None:
        gauge = tube[0].gauge(error_record - nominal_record, tube[1])
    low, high = problem.wheel_speed_bounds
    return ClosedLoopResult(
        time=times,
        pose=poses,
        reference=reference_record,
        error=error_record,
        nominal=nominal_record,
        feedback=feedback,
        nominal_feedback=nominal_feedback,
        wheel_speeds=wheels,
        status=status.astype(np.int8),
        source=source.astype(np.int8),
        iterations=iterations.astype(np.int32),
        solve_time=solve_time.astype(np.float64),
        step_time=step_time,
        tube_gauge=gauge,
        state_violation=np.maximum(
            np.max(np.abs(error_record) - problem.error_limit, axis=1), 0.0),
        input_violation=np.maximum(np.max(np.maximum(wheels - high, low - wheels), axis=1), 0.0)
        if steps else np.empty(0),
        saturated=saturated.astype(bool),
        recovered=recovered.astype(bool),
        slip_estimate=None if estimates is None else np.array(estimates).reshape(-1, 2),
        plant_slip=None if plant_slip is None else np.array(plant_slip, dtype=np.float64)[
            :steps].reshape(-1, 2),
    )
